"""Actor-critic networks and the running observation normaliser."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from catwarp.distributed import SINGLE, Dist

LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def gaussian_log_prob(x: torch.Tensor, mu: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
  """log N(x; mu, exp(log_std)^2) summed over the last axis: x, mu (B, na), log_std (na,) -> (B,).

  Written out rather than through torch.distributions, whose argument checks read the device
  (a host synchronisation, which CUDA-graph capture forbids)."""
  z = (x - mu) * torch.exp(-log_std)
  return (-0.5 * z * z - log_std - LOG_SQRT_2PI).sum(-1)


def gaussian_entropy(log_std: torch.Tensor) -> torch.Tensor:
  """Entropy of a diagonal Gaussian with state-independent log_std (na,): a scalar."""
  return (0.5 + LOG_SQRT_2PI + log_std).sum()


def mlp(n_in: int, hidden: tuple[int, ...], n_out: int) -> nn.Sequential:
  layers: list[nn.Module] = []
  for h in hidden:
    layers += [nn.Linear(n_in, h), nn.ELU()]
    n_in = h
  layers.append(nn.Linear(n_in, n_out))
  return nn.Sequential(*layers)


ALIGN = 8
"""Columns that a matrix's rows are padded to for cuBLAS's aligned GEMM kernels (16 bytes or more in
float32 and bfloat16): g1-flat's 49 observations would otherwise send the first layer of both
networks to its slow unaligned (align1) kernels."""


def aligned_width(n: int) -> int:
  """n rounded up to a multiple of ALIGN."""
  return -(-n // ALIGN) * ALIGN


def mlp_aligned(net: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
  """net(x[:, :in_features]) for x (B, aligned_width(in_features)) zero-padded past in_features, with
  rows 16-byte aligned (a view into a wider table will do): the first layer's weight is padded with
  zero columns alike, so its GEMMs (forward, and the weight gradient) run aligned. The padding adds
  exact zeros, and the padded weight's gradient is sliced back to the (out, in_features) parameter.
  Unpadded x (B, in_features) is the plain pass."""
  first = net[0]
  pad = x.shape[-1] - first.in_features
  h = F.linear(x, F.pad(first.weight, (0, pad)) if pad else first.weight, first.bias)
  for layer in list(net)[1:]:
    h = layer(h)
  return h


class RunningNorm(nn.Module):
  """x -> (x - mean) / sqrt(var + eps), with mean/var over every batch seen (parallel Welford)."""

  def __init__(self, size: int, eps: float = 1e-5, clip: float = 5.0):
    super().__init__()
    self.eps, self.clip = eps, clip
    self.register_buffer("mean", torch.zeros(size))
    self.register_buffer("var", torch.ones(size))
    self.register_buffer("count", torch.tensor(0.0))

  @torch.no_grad()
  def update(self, x: torch.Tensor, dist: Dist = SINGLE) -> None:
    """x: (B, size), this rank's batch. With several ranks (each with the same B) the merged batch is
    every rank's: its moments take two all-reduces; a single process takes them in one var_mean."""
    b = x.shape[0] * dist.world_size
    if dist.enabled:
      mean = dist.all_reduce_(x.sum(0)) / b
      var = dist.all_reduce_((x - mean).pow(2).sum(0)) / b
    else:  # the same moments in one kernel (this runs twice in every policy step)
      var, mean = torch.var_mean(x, dim=0, correction=0)
    total = self.count + b
    d = mean - self.mean
    self.mean += d * (b / total)
    self.var.copy_((self.var * self.count + var * b + d * d * self.count * b / total) / total)
    self.count.copy_(total)

  def forward(self, x: torch.Tensor) -> torch.Tensor:
    return ((x - self.mean) / torch.sqrt(self.var + self.eps)).clamp(-self.clip, self.clip)


class ActorCritic(nn.Module):
  """Gaussian policy mu_theta(s) with a state-independent std, and a value function V(s).

  obs: (B, num_obs), critic_obs: (B, num_critic_obs), actions: (B, num_actions).
  """

  def __init__(
    self,
    num_obs: int,
    num_critic_obs: int,
    num_actions: int,
    actor_hidden: tuple[int, ...] = (512, 256, 128),
    critic_hidden: tuple[int, ...] = (512, 256, 128),
    init_std: float = 1.0,
    normalize_obs: bool = True,
  ):
    super().__init__()
    self.num_obs, self.num_critic_obs, self.num_actions = num_obs, num_critic_obs, num_actions
    self.actor = mlp(num_obs, tuple(actor_hidden), num_actions)
    self.critic = mlp(num_critic_obs, tuple(critic_hidden), 1)
    self.log_std = nn.Parameter(torch.full((num_actions,), float(torch.log(torch.tensor(init_std)))))
    self.obs_norm = RunningNorm(num_obs) if normalize_obs else nn.Identity()
    self.critic_obs_norm = RunningNorm(num_critic_obs) if normalize_obs else nn.Identity()

  def update_normalizers(self, obs: torch.Tensor, critic_obs: torch.Tensor, dist: Dist = SINGLE) -> None:
    if isinstance(self.obs_norm, RunningNorm):
      self.obs_norm.update(obs, dist)
      self.critic_obs_norm.update(critic_obs, dist)

  def normalize(self, obs: torch.Tensor, critic_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(obs, critic_obs) through the running normalisers, which this leaves as they are."""
    return self.obs_norm(obs), self.critic_obs_norm(critic_obs)

  def mu(self, obs: torch.Tensor) -> torch.Tensor:
    return self.actor(self.obs_norm(obs))

  def value_normalized(self, critic_obs_n: torch.Tensor) -> torch.Tensor:
    """V of normalised critic inputs (..., num_critic_obs) -> (...)."""
    return self.critic(critic_obs_n).squeeze(-1)

  def heads_aligned(self, obs_n: torch.Tensor, critic_obs_n: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(mu (B, na), V (B,)) of normalised inputs, zero-padded to aligned widths or not (see mlp_aligned)."""
    return mlp_aligned(self.actor, obs_n), mlp_aligned(self.critic, critic_obs_n).squeeze(-1)

  def value(self, critic_obs: torch.Tensor) -> torch.Tensor:
    """(B,) values."""
    return self.critic(self.critic_obs_norm(critic_obs)).squeeze(-1)

  def act(
    self, obs: torch.Tensor, noise: torch.Tensor | None = None
  ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Sample a = mu(obs) + std * noise, noise ~ N(0, 1) (B, na) drawn here unless given:
    (actions (B, na), log_prob (B,), mu (B, na))."""
    mu = self.mu(obs)
    actions = mu + self.log_std.exp() * (torch.randn_like(mu) if noise is None else noise)
    return actions, gaussian_log_prob(actions, mu, self.log_std), mu

  def log_prob(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(log pi(actions | obs) (B,), mu (B, na))."""
    mu = self.mu(obs)
    return gaussian_log_prob(actions, mu, self.log_std), mu
