"""The CUDA-graph paths (captured PPO update, captured rollout half-steps) against the eager ones.

These need a CUDA device, so CI on the CPU skips them; they are run on the GPU machine with the
benchmarks (bench/README.md). The eager code they compare against is what the CPU tests cover.
"""

import copy
import dataclasses
import functools

import pytest
import torch
import warp as wp

from catwarp.config import AccelConfig, CaTConfig, EnvConfig, PPOConfig, RunConfig
from catwarp.modules import ActorCritic
from catwarp.ppo import PPO, Rollout

pytestmark = pytest.mark.skipif(
  not (torch.cuda.is_available() and wp.is_cuda_available()), reason="needs a CUDA device"
)


@pytest.fixture(autouse=True)
def full_fp32():
  old = torch.backends.cuda.matmul.allow_tf32
  torch.backends.cuda.matmul.allow_tf32 = False
  yield
  torch.backends.cuda.matmul.allow_tf32 = old


def random_rollout(seed, T=6, N=64, obs=5, act=3, dev="cuda"):
  g = torch.Generator(device="cpu").manual_seed(seed)
  r = Rollout.empty(T, N, obs, obs, act, dev)
  for name in ("obs", "actions", "log_probs", "values", "mu"):
    getattr(r, name).copy_(torch.randn(getattr(r, name).shape, generator=g))
  r.critic_obs.copy_(r.obs)
  r.log_probs.mul_(0.1).sub_(3.0)
  r.rewards.copy_(torch.rand(T, N, generator=g))
  r.delta.copy_(0.2 * torch.rand(T, N, generator=g))
  dones = (torch.rand(T, N, generator=g) < 0.1).float()  # drawn on the CPU generator, then copied over
  r.dones.copy_(dones)
  r.timeouts.copy_(dones * (torch.rand(T, N, generator=g) < 0.5).float())
  return r


@pytest.mark.parametrize(
  "schedule, fused, compiled, bf16, symmetry",
  [
    ("fixed", False, False, False, 0.0),
    ("adaptive", False, False, False, 0.0),
    ("adaptive", True, False, False, 0.0),
    ("adaptive", True, True, False, 0.0),
    ("adaptive", True, True, True, 0.0),
    ("adaptive", True, True, False, 1.0),  # the symmetry loss in the captured, compiled update
  ],
)
def test_graph_update_matches_eager(schedule, fused, compiled, bf16, symmetry):
  import numpy as np

  from catwarp.symmetry import Mirror

  cfg = PPOConfig(
    epochs=3,
    minibatch_size=96,
    lr=1e-3,
    lr_schedule=schedule,
    value_clip=0.2,
    symmetry_coef=symmetry,
  )
  # a mirror of 5 observations and 3 actions: two pairs swapped, the rest negated
  mirror = Mirror(np.array([1, 0, 2, 4, 3]), np.array([1.0, 1.0, -1.0, 1.0, 1.0]), np.array([1, 0, 2]),
                  np.array([1.0, 1.0, -1.0])).on("cuda") if symmetry else None  # fmt: skip
  accel = AccelConfig(fused_adam=fused, compile="on" if compiled else "off", bf16=bf16)
  runs = {}
  for graphs in (False, True):
    torch.manual_seed(0)
    pol = ActorCritic(5, 5, 3, (32, 16), (32, 16)).cuda()
    ppo = PPO(pol, cfg, torch.device("cuda"), accel=dataclasses.replace(accel, cuda_graph_update=graphs), mirror=mirror)
    r = random_rollout(0)
    infos = []
    for it in range(3):  # eager warm-up, capture + replay, replay on new data in the same buffers
      fresh = random_rollout(it)
      for name in (
        "obs",
        "critic_obs",
        "actions",
        "log_probs",
        "values",
        "mu",
        "rewards",
        "delta",
        "dones",
        "timeouts",
      ):
        getattr(r, name).copy_(getattr(fresh, name))
      torch.manual_seed(100 + it)  # the same minibatch permutations in both runs
      infos.append(ppo.update(r, torch.randn(64, device="cuda"), progress=0.1))
    runs[graphs] = (pol, infos, ppo)
  (pe, ie, _), (pg, ig, ppo_g) = runs[False], runs[True]
  assert ppo_g.captured
  for a, b in zip(pe.parameters(), pg.parameters()):
    torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
  for a, b in zip(ie, ig):
    assert a.keys() == b.keys()
    for k in a:
      assert a[k] == pytest.approx(b[k], rel=1e-3, abs=1e-5), k


@pytest.mark.parametrize("compiled", [False, True])
def test_graph_rollout_stores_what_the_policy_computes(compiled):
  """The replayed half-step graphs read the live env buffers, update the normalisers and store what
  the eager policy computes at each step. (GPU physics is not bitwise repeatable, since contacts are
  ordered by atomics, so two separate envs drift apart: each step is checked against a shadow policy
  fed the stored observations instead.)"""
  from catwarp.env import Env
  from catwarp.runner import Runner
  from catwarp.tasks import make_task

  env = Env(make_task("g1-flat"), EnvConfig(nworld=32, device="cuda:0", seed=3), CaTConfig())
  torch.manual_seed(0)
  runner = Runner(
    env,
    PPOConfig(horizon=8),
    RunConfig(console=False, log_dir="/tmp/catwarp-test"),
    accel=AccelConfig(cuda_graph_rollout=True, compile="on" if compiled else "off", tf32=False),
  )
  shadow = copy.deepcopy(runner.policy)  # same weights (no update runs here), fresh normalisers
  views, close = runner.collector.views, functools.partial(torch.testing.assert_close, rtol=1e-4, atol=1e-4)
  previous = None
  for k in range(3):  # eager, capture + replay, replay
    last = runner.collect().clone()
    assert (runner.collector.rollout_graphs is not None) == (k > 0)
    r = runner.rollout
    for t in range(r.obs.shape[0]):
      shadow.update_normalizers(r.obs[t], r.critic_obs[t])
      log_prob, mu = shadow.log_prob(r.obs[t], r.actions[t])
      close(r.mu[t], mu, msg=f"mu, collect {k}, step {t}")
      close(r.log_probs[t], log_prob, atol=1e-3, rtol=1e-4, msg=f"log_prob, collect {k}, step {t}")
      close(r.values[t], shadow.value(r.critic_obs[t]), msg=f"value, collect {k}, step {t}")
      if t:
        assert not torch.equal(r.obs[t], r.obs[t - 1]), "the graph read a stale observation"
    close(last, shadow.value(views["critic_obs"]), msg="bootstrap value")
    close(r.actions[-1], views["actions"])
    close(r.rewards[-1], views["reward"])
    close(r.dones[-1], views["done"].float())
    if previous is not None:
      assert not torch.equal(r.obs, previous), "a replayed rollout stored the last one again"
    previous = r.obs.clone()
  close(runner.policy.obs_norm.mean, shadow.obs_norm.mean)
  assert float(runner.policy.obs_norm.count) == 3 * r.obs.shape[0] * 32
