"""CaT-PPO: rollout storage on the device, CaT-GAE (gae.py) and the clipped-surrogate update."""

from __future__ import annotations

import dataclasses

import torch

from catwarp.config import PPOConfig
from catwarp.gae import cat_gae
from catwarp.modules import ActorCritic


class NonFiniteLossError(RuntimeError):
  pass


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

  @classmethod
  def empty(cls, horizon: int, n: int, num_obs: int, num_critic_obs: int, num_actions: int, device) -> Rollout:
    z = lambda *s: torch.zeros((horizon, n, *s), device=device)  # noqa: E731
    return cls(
      z(num_obs), z(num_critic_obs), z(num_actions), z(), z(), z(num_actions), z(), z(), z(), z(), z()
    )


class PPO:
  def __init__(self, policy: ActorCritic, cfg: PPOConfig, device: torch.device):
    self.policy, self.cfg, self.device = policy, cfg, device
    self.optimizer = torch.optim.Adam(policy.parameters(), lr=cfg.lr)
    self.lr = cfg.lr

  def set_lr(self, lr: float) -> None:
    self.lr = lr
    for g in self.optimizer.param_groups:
      g["lr"] = lr

  def update(self, rollout: Rollout, last_values: torch.Tensor, progress: float) -> dict[str, float]:
    """CaT-GAE then `epochs` passes of minibatch updates. Returns diagnostics (host floats)."""
    c = self.cfg
    rewards = rollout.rewards if c.reward_clip_min is None else rollout.rewards.clamp_min(c.reward_clip_min)
    adv, returns = cat_gae(
      rewards, rollout.values, last_values, rollout.terminal_values, rollout.delta, rollout.dones,
      rollout.timeouts, c.gamma, c.lam,
    )  # fmt: skip
    flat = lambda x: x.reshape(-1, *x.shape[2:])  # noqa: E731
    obs, cobs, act = flat(rollout.obs), flat(rollout.critic_obs), flat(rollout.actions)
    old_logp, old_v, old_mu = flat(rollout.log_probs), flat(rollout.values), flat(rollout.mu)
    adv, returns = flat(adv), flat(returns)
    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    old_std = self.policy.log_std.detach().exp()
    total = obs.shape[0]
    mb = min(c.minibatch_size, total)
    n_mb = max(1, total // mb)
    sums = torch.zeros(6, device=self.device)
    steps = 0
    for _ in range(c.epochs):
      perm = torch.randperm(total, device=self.device)
      for i in range(n_mb):
        idx = perm[i * mb : (i + 1) * mb]
        dist = self.policy.distribution(obs[idx])
        logp = dist.log_prob(act[idx]).sum(-1)
        ratio = torch.exp(logp - old_logp[idx])
        a = adv[idx]
        surrogate = -torch.min(ratio * a, torch.clamp(ratio, 1 - c.clip, 1 + c.clip) * a).mean()
        v = self.policy.value(cobs[idx])
        v_loss = (v - returns[idx]).pow(2)
        if c.value_clip is not None:  # Eq. 8-9
          v_clipped = old_v[idx] + (v - old_v[idx]).clamp(-c.value_clip, c.value_clip)
          v_loss = torch.max(v_loss, (v_clipped - returns[idx]).pow(2))
        v_loss = v_loss.mean()
        entropy = dist.entropy().sum(-1).mean()
        loss = surrogate + 0.5 * c.value_coef * v_loss - c.entropy_coef * entropy
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if c.max_grad_norm is not None:
          torch.nn.utils.clip_grad_norm_(self.policy.parameters(), c.max_grad_norm)
        self.optimizer.step()
        with torch.no_grad():
          std = dist.stddev
          # KL(old || new) of diagonal Gaussians, per sample summed over actions.
          kl = (
            torch.log(std / old_std) + (old_std.pow(2) + (old_mu[idx] - dist.mean).pow(2)) / (2 * std.pow(2)) - 0.5
          ).sum(-1).mean()
          clipfrac = ((ratio - 1).abs() > c.clip).float().mean()
          sums += torch.stack([loss.detach(), surrogate.detach(), v_loss.detach(), entropy.detach(), kl, clipfrac])
        steps += 1
        if c.lr_schedule == "adaptive":  # Eq. 7 (reads kl on the host once per minibatch)
          k = float(kl)
          if k > 2 * c.desired_kl:
            self.set_lr(max(1e-5, self.lr / 1.5))
          elif k < 0.5 * c.desired_kl:
            self.set_lr(min(1e-2, self.lr * 1.5))
    if c.lr_schedule == "linear":
      self.set_lr(c.lr * max(0.0, 1.0 - progress))
    means = (sums / steps).tolist()
    if not all(map(lambda x: x == x and abs(x) != float("inf"), means)):
      raise NonFiniteLossError(f"non-finite PPO loss {means}; aborting so no checkpoint is written from it")
    with torch.no_grad():
      var_r = returns.var()
      explained = float(1 - (returns - old_v).var() / var_r) if float(var_r) > 0 else 0.0
    keys = ("loss", "surrogate", "value_loss", "entropy", "approx_kl", "clipfrac")
    return {**dict(zip(keys, means)), "explained_variance": explained, "lr": self.lr}
