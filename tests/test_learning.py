"""The whole machinery learns: cart-pole built with MjSpec, same env, kernels and CaT-PPO, on the CPU.

The reward drives the cart right forever; only the hard CaT constraint |x| <= 0.5 keeps it on the
rail. Success needs the pole balanced (return) and the constraint learnt from delta (violations fall).
"""

import numpy as np
import pytest

from catwarp.config import EnvConfig, PPOConfig, RunConfig
from catwarp.env import Env
from catwarp.runner import Runner
from catwarp.tasks import make_task
from tests.helpers import WALKING_G1


@pytest.mark.slow
def test_cartpole_learns_return_and_constraint(tmp_path):
  env = Env(make_task("cartpole"), EnvConfig(nworld=64, decimation=2, episode_length_s=4.0, device="cpu", seed=0))
  ppo = PPOConfig(horizon=32, minibatch_size=512, actor_hidden=(64, 64), critic_hidden=(64, 64), lr=1e-3, init_std=0.5)
  run = RunConfig(max_iterations=70, log_dir=str(tmp_path), run_name="cp", save_interval=1000, console=False)
  torch_seed(0)
  history = Runner(env, ppo, run).learn()
  first, last = history[:5], history[-5:]
  mean = lambda rows, k: float(np.mean([r[k] for r in rows]))  # noqa: E731
  # return: a falling pole collects ~1 per step for well under a second; balanced for the 4 s episode
  # (200 policy steps) it collects >= 200 * cos(theta) ~ 180 plus the speed term.
  assert mean(first, "episode_return") < 60
  assert mean(last, "episode_return") > 180
  assert mean(last, "episode_length_s") > 3.8
  # the reward pushes the cart off the rail once it balances; CaT brings the violations back down
  peak = max(r["violation/cart_position"] for r in history)
  assert peak > 0.15
  assert mean(last, "violation/cart_position") < 0.02
  assert mean(last, "delta") < 0.1 * max(r["delta"] for r in history)


def torch_seed(s: int) -> None:
  import torch

  torch.manual_seed(s)


def test_committed_g1_policy_walks_on_the_cpu():
  """The kept walking policy (tests/data/g1_flat_walking: 240 s on an H200, passed the evaluation
  suite there) tracks 0.6 m/s on Warp's CPU device.

  Guards the observation layout, kernels and checkpoint format against silent changes.
  """

  from catwarp.evaluate import evaluate_checkpoint

  ckpt = WALKING_G1
  result = evaluate_checkpoint(str(ckpt), trials=4, duration_s=5.0, device="cpu")
  assert result.falls == 0.0
  assert result.metrics["track_lin"] > 0.7  # 0.78 here; a standing or falling robot scores < 0.25 at 0.6 m/s
  assert result.hard_violation_rate < 0.01
