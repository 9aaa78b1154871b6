"""Rollouts: the policy steps the env through its zero-copy views and every step is stored for the
update, with no host synchronisation; on CUDA each half-step is replayed as a captured graph."""

from __future__ import annotations

import torch

from catwarp.config import AccelConfig
from catwarp.distributed import Dist
from catwarp.env import Env
from catwarp.modules import ActorCritic
from catwarp.ppo import Rollout


class Collector:
  """Fills `rollout` (horizon steps of env.nworld worlds) with `policy` acting in `env`."""

  def __init__(self, env: Env, policy: ActorCritic, horizon: int, dist: Dist, accel: AccelConfig):
    self.env, self.policy, self.horizon, self.dist = env, policy, horizon, dist
    t, dev = env.task, env.torch_device
    self.rollout = Rollout.empty(horizon, env.nworld, t.num_obs, t.num_critic_obs, t.num_actions, dev)
    names = ("obs", "critic_obs", "actions", "reward", "delta", "done", "timeout", "terminal_obs", "nonfinite")
    self.views = {k: env.view(k) for k in names}
    self.last_values = torch.zeros(env.nworld, device=dev)
    # The critic's normalised inputs of one rollout, (2 x horizon + 1, N, num_critic_obs): s_t for
    # t < T, then s_terminal of each step, then s_T. The critic runs once over all of them after the
    # last step (one large batch instead of 2 x horizon + 1 small ones); its weights do not change
    # within a rollout and each row was normalised with the statistics of its own step.
    self.critic_in = torch.zeros((2 * horizon + 1, env.nworld, t.num_critic_obs), device=dev)
    self.noise = torch.zeros((env.nworld, t.num_actions), device=dev)  # N(0, 1) of each policy step
    self.use_graphs = accel.cuda_graph_rollout and dev.type == "cuda"
    # The policy half-step's maths and the s_terminal normalisation; with --accel.compile (on, or auto on
    # CUDA) Inductor fuses each into a few kernels (the rollout's policy cost is kernel latency, not arithmetic).
    self._policy_step, self._norm_critic = self._policy_maths, policy.critic_obs_norm
    if accel.compiles_part("rollout", dev):
      self._policy_step = torch.compile(self._policy_maths, fullgraph=True, dynamic=False)
      self._norm_critic = torch.compile(policy.critic_obs_norm, fullgraph=True, dynamic=False)
    self.c_max_view = env.view("c_max")
    self.rollout_graphs = None
    self.collects = 0

  def _policy_maths(
    self, obs: torch.Tensor, cobs: torch.Tensor, noise: torch.Tensor, update: bool
  ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """obs (N, no), critic obs (N, nc), noise (N, na) -> actions, log pi (N,), mu, normalised critic obs.
    With `update`, the normalisers take this batch first."""
    pol = self.policy
    if update:
      pol.update_normalizers(obs, cobs)
    actions, log_prob, mu = pol.act(obs, noise)
    return actions, log_prob, mu, pol.critic_obs_norm(cobs)

  def _act(self, t: int) -> None:
    """Policy half of step t: normalise, sample, store s_t, a_t, log pi, mu and the critic's input; set the env's actions."""
    v, r = self.views, self.rollout
    obs, cobs = v["obs"], v["critic_obs"]
    self.noise.normal_()  # drawn in place, outside the compiled maths: the same draws either way
    # with several ranks the normalisers reduce over them, outside any graph (collect)
    actions, log_prob, mu, cobs_n = self._policy_step(obs, cobs, self.noise, not self.dist.enabled)
    r.obs[t].copy_(obs)
    r.critic_obs[t].copy_(cobs)
    r.actions[t].copy_(actions)
    r.log_probs[t].copy_(log_prob)
    r.mu[t].copy_(mu)
    self.critic_in[t].copy_(cobs_n)
    v["actions"].copy_(actions)

  def _record(self, t: int) -> None:
    """Env half of step t: store r_t, delta_t, done, time-out and the critic's input s_terminal."""
    v, r = self.views, self.rollout
    r.rewards[t].copy_(v["reward"])
    r.delta[t].copy_(v["delta"])
    r.dones[t].copy_(v["done"])
    r.timeouts[t].copy_(v["timeout"])
    r.nonfinite[t].copy_(v["nonfinite"])
    self.critic_in[self.horizon + t].copy_(self._norm_critic(v["terminal_obs"]))

  def _critic_pass(self) -> None:
    """After the last step: V(s_t), V(s_terminal) of timed-out worlds and V(s_T), in one critic pass."""
    T, r = self.horizon, self.rollout
    self.critic_in[2 * T].copy_(self._norm_critic(self.views["critic_obs"]))
    values = self.policy.value_normalized(self.critic_in)  # (2T + 1, N)
    r.values.copy_(values[:T])
    r.terminal_values.copy_(values[T : 2 * T] * r.timeouts)
    self.last_values.copy_(values[2 * T])

  def _capture_rollout(self) -> None:
    """One CUDA graph per half-step (2 x horizon + 1, one memory pool, replayed in capture order)."""
    pool = torch.cuda.graph_pool_handle()
    acts, records = [], []
    for t in range(self.horizon):
      for fn, graphs in ((self._act, acts), (self._record, records)):
        g = torch.cuda.CUDAGraph()
        with torch.cuda.graph(g, pool=pool):
          fn(t)
        graphs.append(g)
    last = torch.cuda.CUDAGraph()
    with torch.cuda.graph(last, pool=pool):
      self._critic_pass()
    self.rollout_graphs = (acts, records, last)

  def half_steps(self):
    """The rollout's parts as collect runs them (replays of their graphs once captured, else eager):
    (act(t), record(t), final()), the policy half of step t, its storage half, and the critic pass
    after the last step. For benchmarks that time them alone; training calls collect()."""
    g = self.rollout_graphs
    if g:
      return (lambda t: g[0][t].replay()), (lambda t: g[1][t].replay()), g[2].replay
    return self._act, self._record, self._critic_pass

  @torch.no_grad()
  def collect(self) -> torch.Tensor:
    """Fill the rollout storage; returns V(s_T) (N,). No host synchronisation inside.

    With CUDA graphs, the first collect runs eagerly (it warms up every kernel) and the next one
    captures the policy's half-steps; a step is then three graph launches: policy, env, storage."""
    if self.use_graphs and self.rollout_graphs is None and self.collects > 0:
      self._capture_rollout()
    graphs = self.rollout_graphs
    for t in range(self.horizon):
      if self.dist.enabled:
        self.policy.update_normalizers(self.views["obs"], self.views["critic_obs"], self.dist)
      if graphs:
        graphs[0][t].replay()
      else:
        self._act(t)
      self.env.step()
      self.dist.all_reduce_(self.c_max_view, "max")  # c_max: moving average of the global batch max
      if graphs:
        graphs[1][t].replay()
      else:
        self._record(t)
    if graphs:
      graphs[2].replay()
    else:
      self._critic_pass()
    self.collects += 1
    return self.last_values
