"""Generalised advantage estimation with CaT (paper Eq. 2).

delta_t, the termination probability, scales the reward and both the bootstrap and the trace:
  TD_t = (1 - delta_t) * (r_t + gamma * V_next_t) - V(s_t)
  A_t  = TD_t + gamma * lambda * (1 - delta_t) * (1 - done_t) * A_{t+1}
where V_next_t is V(s_{t+1}) inside an episode, V(s_terminal) after a time-out (bootstrapped) and 0
after a real termination (a fall).
"""

from __future__ import annotations

import torch


def cat_gae(
  rewards: torch.Tensor,
  values: torch.Tensor,
  last_values: torch.Tensor,
  terminal_values: torch.Tensor,
  delta: torch.Tensor,
  dones: torch.Tensor,
  timeouts: torch.Tensor,
  gamma: float,
  lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
  """All (T, N) except last_values (N,) = V(s_T). Returns (advantages, returns), both (T, N)."""
  horizon = rewards.shape[0]
  dones, timeouts = dones.float(), timeouts.float()
  keep = 1.0 - delta
  advantages = torch.zeros_like(rewards)
  next_adv = torch.zeros_like(last_values)
  next_values = last_values
  for t in reversed(range(horizon)):
    bootstrap = (1.0 - dones[t]) * next_values + timeouts[t] * terminal_values[t]
    td = keep[t] * (rewards[t] + gamma * bootstrap) - values[t]
    next_adv = td + gamma * lam * keep[t] * (1.0 - dones[t]) * next_adv
    advantages[t] = next_adv
    next_values = values[t]
  return advantages, advantages + values
