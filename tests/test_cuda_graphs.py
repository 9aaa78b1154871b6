"""The CUDA-graph paths (captured PPO update, captured rollout half-steps) against the eager ones.

These need a CUDA device, so CI on the CPU skips them; they are run on the GPU machine with the
benchmarks (bench/README.md). The eager code they compare against is what the CPU tests cover.
"""

import dataclasses

import pytest
import torch
import warp as wp

from catwarp.config import CaTConfig, EnvConfig, PPOConfig, RunConfig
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
  r.dones.copy_((torch.rand(T, N, generator=g) < 0.1).float())
  r.timeouts.copy_(r.dones * (torch.rand(T, N, generator=g) < 0.5).float())
  return r


@pytest.mark.parametrize("schedule", ["fixed", "adaptive"])
def test_graph_update_matches_eager(schedule):
  cfg = PPOConfig(epochs=3, minibatch_size=96, lr=1e-3, lr_schedule=schedule, value_clip=0.2)
  runs = {}
  for graphs in (False, True):
    torch.manual_seed(0)
    pol = ActorCritic(5, 5, 3, (32, 16), (32, 16)).cuda()
    ppo = PPO(pol, dataclasses.replace(cfg, cuda_graphs=graphs), torch.device("cuda"))
    r = random_rollout(0)
    infos = []
    for it in range(3):  # eager warm-up, capture + replay, replay on new data in the same buffers
      fresh = random_rollout(it)
      for name in ("obs", "critic_obs", "actions", "log_probs", "values", "mu", "rewards", "delta", "dones", "timeouts"):
        getattr(r, name).copy_(getattr(fresh, name))
      torch.manual_seed(100 + it)  # the same minibatch permutations in both runs
      infos.append(ppo.update(r, torch.randn(64, device="cuda"), progress=0.1))
    runs[graphs] = (pol, infos, ppo)
  (pe, ie, _), (pg, ig, ppo_g) = runs[False], runs[True]
  assert ppo_g._graph is not None
  for a, b in zip(pe.parameters(), pg.parameters()):
    torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
  for a, b in zip(ie, ig):
    assert a.keys() == b.keys()
    for k in a:
      assert a[k] == pytest.approx(b[k], rel=1e-3, abs=1e-5), k


def test_graph_rollout_matches_eager():
  from catwarp.env import Env
  from catwarp.runner import Runner
  from catwarp.tasks import make_task

  rollouts = {}
  for graphs in (False, True):
    env = Env(make_task("g1-flat"), EnvConfig(nworld=32, device="cuda:0", seed=3), CaTConfig())
    torch.manual_seed(0)
    ppo = PPOConfig(horizon=8, cuda_graphs=graphs, init_std=1e-6)  # near-deterministic actions
    runner = Runner(env, ppo, RunConfig(console=False, log_dir="/tmp/catwarp-test"))
    out = []
    for _ in range(3):  # eager, capture + replay, replay
      last = runner.collect().clone()
      out.append({k: v.clone() for k, v in dataclasses.asdict(runner.rollout).items()} | {"last": last})
    rollouts[graphs] = out
    assert (runner.rollout_graphs is not None) == graphs
    del runner, env
  for e, g in zip(rollouts[False], rollouts[True]):
    for k in e:
      torch.testing.assert_close(e[k], g[k], rtol=1e-3, atol=1e-3, msg=k)
