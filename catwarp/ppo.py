"""CaT-PPO: rollout storage on the device, CaT-GAE (gae.py) and the clipped-surrogate update."""

from __future__ import annotations

import contextlib
import dataclasses
import time

import torch
import torch.nn.functional as F

from catwarp.config import AccelConfig, PPOConfig
from catwarp.distributed import SINGLE, Dist
from catwarp.gae import cat_gae
from catwarp.modules import ActorCritic, aligned_width, gaussian_entropy, gaussian_log_prob, mlp_aligned
from catwarp.symmetry import TorchMirror, symmetry_loss


class NonFiniteLossError(RuntimeError):
  pass


STAT_KEYS = ("loss", "surrogate", "value_loss", "entropy", "approx_kl", "clipfrac", "symmetry")
"""The update's diagnostics, means over its minibatch steps (`symmetry`: L_sym of Eq. 5, 0 when off)."""


@dataclasses.dataclass
class Rollout:
  """One iteration of experience, every tensor (T, N, ...) on the env's device."""

  obs: torch.Tensor
  critic_obs: torch.Tensor
  actions: torch.Tensor
  log_probs: torch.Tensor
  values: torch.Tensor
  mu: torch.Tensor
  rewards: torch.Tensor
  delta: torch.Tensor
  dones: torch.Tensor
  timeouts: torch.Tensor
  terminal_values: torch.Tensor
  nonfinite: torch.Tensor
  """1 where the step left a non-finite state (the env reset that world): the update leaves the
  sample out. 0 everywhere in a rollout made without the env (tests)."""

  @classmethod
  def empty(cls, horizon: int, n: int, num_obs: int, num_critic_obs: int, num_actions: int, device) -> Rollout:
    z = lambda *s: torch.zeros((horizon, n, *s), device=device)  # noqa: E731
    return cls(z(num_obs), z(num_critic_obs), z(num_actions), z(), z(), z(num_actions), z(), z(), z(), z(), z(), z())


class PPO:
  """The CaT-PPO update. Every step of it runs on the device with no host synchronisation:
  CaT-GAE, advantage normalisation, `epochs` x minibatches of clipped-surrogate steps with gradient
  clipping, Adam and the Eq. 7 adaptive learning rate (a device tensor, so Adam is `capturable`).

  On CUDA with `accel.cuda_graph_update`, the whole update is captured once as one CUDA graph and replayed
  every iteration (the first update runs eagerly: it creates Adam's state and the gradients, which
  the graph then updates in place). Eager and graph run the same code (`_body`).

  With several ranks (catwarp.distributed), gradients are averaged every step, advantages are
  normalised with global moments and the adaptive lr follows the mean KL, so every rank applies the
  same step to the same parameters: the update of the global batch.

  With cfg.symmetry_coef beta > 0, `mirror` (the task's M_s and M_a on the device) adds Eq. 6's
  beta L_sym to every minibatch's loss: the mirrored observations are normalised into the update's
  table beside the others, and the actor runs on both.
  """

  def __init__(
    self,
    policy: ActorCritic,
    cfg: PPOConfig,
    device: torch.device,
    dist: Dist = SINGLE,
    accel: AccelConfig | None = None,
    mirror: TorchMirror | None = None,
  ):
    self.policy, self.cfg, self.device, self.dist = policy, cfg, torch.device(device), dist
    if cfg.symmetry_coef > 0 and mirror is None:
      raise ValueError("--ppo.symmetry-coef needs the task's mirror (M_s, M_a): this task's robot declares none")
    self.mirror = mirror if cfg.symmetry_coef > 0 else None
    self.accel = accel = accel or AccelConfig()
    self.cuda = self.device.type == "cuda"
    self.use_graph = accel.cuda_graph_update and self.cuda and not dist.enabled  # collectives stay out of graphs
    t0 = time.perf_counter()
    lr = torch.tensor(float(cfg.lr), device=self.device)
    t_lr = time.perf_counter()
    # On CUDA the step count and lr live on the device (capturable); fused_adam makes it one kernel,
    # and compiling its foreach form fuses it further (Inductor's kernels spread over the whole GPU).
    self.optimizer = torch.optim.Adam(policy.parameters(), lr=lr, capturable=self.cuda, **self._adam_impl())
    self._lr: torch.Tensor = self.optimizer.param_groups[0]["lr"]
    self._adam_step = self.optimizer.step
    t_adam = time.perf_counter()
    if self._compiles("adam") and self.cuda:
      self._adam_step = torch.compile(self.optimizer.step)
    self._graph: torch.cuda.CUDAGraph | None = None
    self._graph_key: tuple | None = None
    self._static: dict[str, torch.Tensor] = {}
    self._loss, self._gae = self._minibatch_loss, cat_gae
    # the loss (forward and backward) and the horizon-long GAE loop, each a few fused kernels
    if self._compiles("loss"):
      self._loss = torch.compile(self._minibatch_loss, fullgraph=True, dynamic=False)
    if self._compiles("gae"):
      self._gae = torch.compile(cat_gae, fullgraph=True, dynamic=False)
    # where the construction's time went (the runner's ppo_s, a start-up stage): the first tensor on
    # the device, the optimiser, the torch.compile wrappers (which import torch's compiler stack)
    self.init_stages_s = {"device_s": t_lr - t0, "adam_s": t_adam - t_lr, "compile_s": time.perf_counter() - t_adam}
    self.updates = 0
    # --ppo.critic-warmup-iterations: the actor's gradients times a device scalar (a captured graph
    # reads it), 0 while frozen; Adam's moments of the actor then stay 0, and so do its steps
    self._gated = cfg.critic_warmup_iterations > 0
    self._actor_gate = torch.ones((), device=self.device)
    actor = {id(p) for p in (*policy.actor.parameters(), policy.log_std)}
    self._gate_mask = [id(p) in actor for p in policy.parameters()]
    self.actor_frozen = False

  # -- learning rate and state -------------------------------------------------------------------------

  @property
  def lr(self) -> float:
    """Current learning rate (reads the device)."""
    return float(self._lr)

  @property
  def captured(self) -> bool:
    """Whether the update now replays a captured CUDA graph."""
    return self._graph is not None

  def freeze_actor(self, frozen: bool) -> None:
    """Whether the next updates leave the actor and its std as they are (critic only); the adaptive
    lr holds meanwhile (the KL is 0). Needs cfg.critic_warmup_iterations > 0 to freeze."""
    if frozen and not self._gated:
      raise ValueError("freezing the actor needs --ppo.critic-warmup-iterations > 0")
    if self.actor_frozen and not frozen:
      self._restart_actor_moments()
    self.actor_frozen = frozen
    if self._gated:
      self._actor_gate.fill_(0.0 if frozen else 1.0)

  @torch.no_grad()
  def _restart_actor_moments(self) -> None:
    """Adam's state of the actor's parameters back to a fresh optimiser's, in place (a captured
    graph reads these tensors). Through the warm-up their moments stayed 0 while their step counts
    ran on, so without this the first updates after it would lack the bias correction of the second
    moment and step several times further than a fresh Adam does."""
    params = list(self.policy.parameters())
    for p, gated in zip(params, self._gate_mask):
      state = self.optimizer.state.get(p)
      if gated and state:
        for key in ("step", "exp_avg", "exp_avg_sq"):
          if key in state:
            state[key].zero_()

  def set_lr(self, lr: float) -> None:
    self._lr.fill_(float(lr))  # in place: a captured graph reads this tensor

  def load_optimizer_state(self, state: dict) -> None:
    """Adam's state from a checkpoint, with the lr as this device's tensor and our capture settings."""
    self.optimizer.load_state_dict(state)
    for g in self.optimizer.param_groups:
      g["lr"] = torch.tensor(float(g["lr"]), device=self.device)
      g["capturable"] = self.cuda
      g.update(self._adam_impl())
    self._lr = self.optimizer.param_groups[0]["lr"]
    self._graph, self._graph_key = None, None

  def _compiles(self, part: str) -> bool:
    return self.accel.compiles_part(part, self.device)

  def _adam_impl(self) -> dict:
    if not self.cuda:
      return {"fused": None, "foreach": False}
    if self.accel.fused_adam and not self._compiles("adam"):
      return {"fused": True, "foreach": None}
    return {"fused": None, "foreach": True}

  # -- the update ------------------------------------------------------------------------------------

  def _buffers(self, rollout: Rollout) -> tuple[int, int, int]:
    """Static buffers for this rollout size: (samples, minibatch size, minibatches per epoch)."""
    c = self.cfg
    total = rollout.rewards.numel()
    mb = min(c.minibatch_size, total)
    n_mb = max(1, total // mb)
    if self._static.get("perms") is None or self._static["perms"].shape != (c.epochs, total):
      n = rollout.rewards.shape[1]
      self._static = {
        "perms": torch.zeros((c.epochs, total), dtype=torch.long, device=self.device),
        "last_values": torch.zeros(n, device=self.device),
        "sums": torch.zeros(len(STAT_KEYS), device=self.device),
        "explained": torch.zeros((), device=self.device),
      }
    return total, mb, n_mb

  def update(self, rollout: Rollout, last_values: torch.Tensor, progress: float) -> dict[str, float]:
    """CaT-GAE then `epochs` passes of minibatch updates. Returns diagnostics (host floats: one sync)."""
    c = self.cfg
    total, mb, n_mb = self._buffers(rollout)
    st = self._static
    st["last_values"].copy_(last_values)
    st["perms"].copy_(torch.argsort(torch.rand((c.epochs, total), device=self.device), dim=1))
    key = (rollout.obs.data_ptr(), tuple(rollout.obs.shape), mb)
    if self.use_graph and self.updates > 0 and self._graph_key != key:
      self._capture(rollout, mb, n_mb, key)
    if self.use_graph and self._graph_key == key:
      self._graph.replay()
    else:
      self._body(rollout, mb, n_mb)
    self.dist.all_reduce_(st["sums"], "mean")  # every rank sees the same losses (and the same NaN)
    self.updates += 1
    if c.lr_schedule == "linear":
      self.set_lr(c.lr * max(0.0, 1.0 - progress))
    elif c.lr_schedule == "adaptive" and not self.actor_frozen:
      self._adapt_lr(st["sums"][4] / (c.epochs * n_mb))
    std = self.policy.log_std.detach().exp().mean().view(1)
    host = torch.cat([st["sums"] / (c.epochs * n_mb), st["explained"].view(1), self._lr.view(1), std]).tolist()
    k = len(STAT_KEYS)
    means, explained, lr, action_std = host[:k], host[k], host[k + 1], host[k + 2]
    if not all(map(lambda x: x == x and abs(x) != float("inf"), means)):
      raise NonFiniteLossError(f"non-finite PPO loss {means}; aborting so no checkpoint is written from it")
    return {**dict(zip(STAT_KEYS, means)), "explained_variance": explained, "lr": lr, "action_std": action_std}

  @torch.no_grad()
  def _adapt_lr(self, kl: torch.Tensor) -> None:
    """Eq. 7 once per update, on the device: lr / 1.5 if the update's mean KL(old || new) over its
    minibatch steps exceeded 2 x desired_kl, lr x 1.5 if it stayed below half of it (lr kept in
    [1e-5, 1e-2]). Once per update, not per minibatch step: within an update the first steps always
    see a KL near 0 (the policy starts as the old one), which would raise lr at every update and
    make it swing between its bounds."""
    c, lr = self.cfg, self._lr
    lr.copy_(
      torch.where(
        kl > 2 * c.desired_kl,
        (lr / 1.5).clamp_min(1e-5),
        torch.where(kl < 0.5 * c.desired_kl, (lr * 1.5).clamp_max(1e-2), lr),
      )
    )

  def _capture(self, rollout: Rollout, mb: int, n_mb: int, key: tuple) -> None:
    graph = torch.cuda.CUDAGraph()
    try:
      with torch.cuda.graph(graph):
        self._body(rollout, mb, n_mb)
    except RuntimeError as e:
      raise RuntimeError(
        f"CUDA-graph capture of the PPO update failed ({e}); --accel.no-cuda-graph-update runs it eagerly"
      ) from e
    self._graph, self._graph_key = graph, key

  def _autocast(self) -> contextlib.AbstractContextManager:
    """bfloat16 autocast for the network passes with accel.bf16, else nothing. A disabled
    torch.autocast still enters the traced graph, and AOTAutograd's cache refuses any graph that
    holds it, so every process traced and partitioned the loss's joint graph again (g1-flat, 2 CPU
    cores, warm caches: the first update took 3.7-4.6 s with it, 2.5 s without). No weight cache:
    casts are recorded into a captured graph, and the weights change between steps."""
    if not self.accel.bf16:
      return contextlib.nullcontext()
    return torch.autocast(self.device.type, dtype=torch.bfloat16, cache_enabled=False)

  def _minibatch_loss(
    self, rows: torch.Tensor, widths: tuple[int, ...], old_log_std: torch.Tensor
  ) -> tuple[torch.Tensor, torch.Tensor]:
    """One minibatch from its rows (B, D) of the update's table: the loss to differentiate and its
    diagnostics [loss, surrogate, value loss, entropy, KL(old || new), clip fraction, L_sym]
    (STAT_KEYS), detached. With `accel.compile` this is what torch.compile fuses (forward and,
    through autograd, backward)."""
    c, pol = self.cfg, self.policy
    parts = rows.split(widths, dim=1)
    obs_mb, cobs_mb = parts[0], parts[1]
    obs_m_mb = parts[2] if self.mirror is not None else None  # the mirrored observations, normalised
    act_mb, mu_old, rest = parts[2 + (obs_m_mb is not None) : 5 + (obs_m_mb is not None)]
    logp_old, v_old, adv_mb, ret, w = rest.unbind(1)  # w: 1, or 0 for a sample left out
    mean = lambda x: (w * x).sum() / w.sum().clamp_min(1.0)  # noqa: E731  (the plain mean when w = 1)
    with self._autocast():
      mu, v = pol.heads_aligned(obs_mb, cobs_mb)  # the plain pass where align_inputs left them unpadded
    mu, v = mu.float(), v.float()  # no-ops in float32
    logp = gaussian_log_prob(act_mb, mu, pol.log_std)
    ratio = torch.exp(logp - logp_old)
    surrogate = -mean(torch.min(ratio * adv_mb, torch.clamp(ratio, 1 - c.clip, 1 + c.clip) * adv_mb))
    v_loss = (v - ret).pow(2)
    if c.value_clip is not None:  # Eq. 8-9
      v_clipped = v_old + (v - v_old).clamp(-c.value_clip, c.value_clip)
      v_loss = torch.max(v_loss, (v_clipped - ret).pow(2))
    v_loss = mean(v_loss)
    entropy = gaussian_entropy(pol.log_std)
    loss = surrogate + 0.5 * c.value_coef * v_loss - c.entropy_coef * entropy
    sym = torch.zeros((), device=mu.device)
    if obs_m_mb is not None:  # Eq. 6: + beta L_sym, the gradient through both passes of the actor
      with self._autocast():
        mu_m = mlp_aligned(pol.actor, obs_m_mb)
      sym = symmetry_loss(mu, mu_m.float(), self.mirror, w)
      loss = loss + c.symmetry_coef * sym
    # KL(old || new) of diagonal Gaussians per sample, summed over actions; "new" is the policy of
    # this forward pass, before the optimiser steps.
    log_std, mu = pol.log_std.detach(), mu.detach()
    kl = mean(
      (
        (log_std - old_log_std)
        + (torch.exp(2 * old_log_std) + (mu_old - mu).pow(2)) / (2 * torch.exp(2 * log_std))
        - 0.5
      ).sum(-1)
    )
    clipfrac = mean(((ratio.detach() - 1).abs() > c.clip).float())
    stats = [loss.detach(), surrogate.detach(), v_loss.detach(), entropy.detach(), kl, clipfrac, sym.detach()]
    return loss, torch.stack(stats)

  def _body(self, rollout: Rollout, mb: int, n_mb: int) -> None:
    """The whole update on the device; results in self._static["sums"/"explained"] and the policy."""
    c, st, pol = self.cfg, self._static, self.policy
    rewards = rollout.rewards if c.reward_clip_min is None else rollout.rewards.clamp_min(c.reward_clip_min)
    adv, returns = self._gae(
      rewards, rollout.values, st["last_values"], rollout.terminal_values, rollout.delta, rollout.dones,
      rollout.timeouts, c.gamma, c.lam,
    )  # fmt: skip
    flat = lambda x: x.reshape(-1, *x.shape[2:])  # noqa: E731
    act, old_logp, old_v, old_mu = (
      flat(rollout.actions),
      flat(rollout.log_probs),
      flat(rollout.values),
      flat(rollout.mu),
    )
    adv, returns = flat(adv), flat(returns)
    # w = 0 leaves out the samples of steps that ended in a non-finite state (their reward and
    # bootstrap are meaningless); the advantages' moments are over every rank's kept samples
    w = 1.0 - flat(rollout.nonfinite)
    adv, returns = torch.where(w > 0, adv, 0.0), torch.where(w > 0, returns, old_v)
    n = self.dist.all_reduce_(w.sum()).clamp_min(2.0)
    mean = self.dist.all_reduce_((w * adv).sum()) / n
    std = (self.dist.all_reduce_((w * (adv - mean).pow(2)).sum()) / (n - 1)).sqrt()
    adv = (adv - mean) / (std + 1e-8)
    with torch.no_grad():
      # 1 - Var(returns - V) / Var(returns) over every rank's kept samples (float64 sums: one reduction)
      r64, e64, w64 = returns.double(), (returns - old_v).double(), w.double()
      sums = torch.stack([w64.sum(), (w64 * r64).sum(), (w64 * r64**2).sum(), (w64 * e64).sum(), (w64 * e64**2).sum()])
      k, sr, srr, se, see = self.dist.all_reduce_(sums).unbind()
      k = k.clamp_min(2.0)
      var_r, var_e = (srr - sr**2 / k) / (k - 1), (see - se**2 / k) / (k - 1)
      st["explained"].copy_(torch.where(var_r > 0, 1 - var_e / var_r, torch.zeros_like(var_r)).float())
      old_log_std = pol.log_std.detach().clone()
      # Every per-sample quantity in one (samples, D) table, the observations normalised once (the
      # normalisers stay fixed during the update): a minibatch is then one gather, not eight.
      # With align_inputs the two observation blocks and the whole row are zero-padded to multiples of
      # ALIGN columns, so that a minibatch's observation blocks start, and its rows run, 16-byte aligned.
      pad = lambda x: F.pad(x, (0, aligned_width(x.shape[1]) - x.shape[1])) if self.accel.align_inputs else x  # noqa: E731
      obs_n, cobs_n = (pad(x) for x in pol.normalize(flat(rollout.obs), flat(rollout.critic_obs)))
      mirrored = [pad(pol.obs_norm(self.mirror.obs(flat(rollout.obs))))] if self.mirror is not None else []
      table = pad(
        torch.cat([obs_n, cobs_n, *mirrored, act, old_mu, torch.stack([old_logp, old_v, adv, returns, w], 1)], 1)
      )
    widths = (obs_n.shape[1], cobs_n.shape[1], *(m.shape[1] for m in mirrored), act.shape[1], act.shape[1], 5)
    widths += (table.shape[1] - sum(widths),)  # the row's padding (0 columns without align_inputs)
    st["sums"].zero_()
    params = list(pol.parameters())
    for e in range(c.epochs):
      for i in range(n_mb):
        loss, stats = self._loss(table[st["perms"][e, i * mb : (i + 1) * mb]], widths, old_log_std)
        # The gradients as new tensors, handed to Adam as .grad: no zeroing and accumulating kernels.
        # Inside a captured graph they live in its memory pool, rewritten at every replay.
        for p, g, gated in zip(params, torch.autograd.grad(loss, params), self._gate_mask):
          p.grad = g * self._actor_gate if gated and self._gated else g
        self.dist.all_reduce_grads_(params)
        if c.max_grad_norm is not None:
          torch.nn.utils.clip_grad_norm_(params, c.max_grad_norm, foreach=self.cuda)
        self._adam_step()
        with torch.no_grad():
          st["sums"].add_(stats)
