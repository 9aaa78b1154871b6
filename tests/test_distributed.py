"""Data parallelism on the CPU: two gloo ranks against one process on the union of their data."""

import dataclasses
import json
import pathlib

import numpy as np
import pytest
import torch

from catwarp import distributed
from catwarp.config import PPOConfig
from catwarp.modules import ActorCritic, RunningNorm
from catwarp.ppo import PPO, Rollout

T, N, OBS, ACT = 5, 6, 3, 2  # per rank: T steps x N worlds


def union_rollout(seed=0, n=2 * N) -> Rollout:
  g = torch.Generator().manual_seed(seed)
  r = Rollout.empty(T, n, OBS, OBS, ACT, "cpu")
  for name in ("obs", "actions", "values", "mu"):
    getattr(r, name).copy_(torch.randn(getattr(r, name).shape, generator=g))
  r.critic_obs.copy_(r.obs)
  r.log_probs.copy_(-2.0 + 0.1 * torch.randn(T, n, generator=g))
  r.rewards.copy_(torch.rand(T, n, generator=g))
  r.delta.copy_(0.2 * torch.rand(T, n, generator=g))
  r.dones.copy_((torch.rand(T, n, generator=g) < 0.15).float())
  r.timeouts.copy_(r.dones * (torch.rand(T, n, generator=g) < 0.5).float())
  r.terminal_values.copy_(torch.randn(T, n, generator=g))
  return r


def worlds(r: Rollout, sl: slice) -> Rollout:
  return Rollout(**{k: v[:, sl].clone() for k, v in dataclasses.asdict(r).items()})


def update_once(rollout: Rollout, last: torch.Tensor, dist=distributed.SINGLE) -> ActorCritic:
  torch.manual_seed(0)
  pol = ActorCritic(OBS, OBS, ACT, (16,), (16,))
  total = rollout.rewards.numel()
  cfg = PPOConfig(epochs=1, minibatch_size=total, lr=1e-2, value_clip=0.3, max_grad_norm=0.5)  # one step
  pol.info = PPO(pol, cfg, torch.device("cpu"), dist).update(rollout, last, progress=0.0)
  return pol


def _update_rank(dist, out: str) -> None:
  r = union_rollout()
  last = torch.linspace(-1, 1, 2 * N)
  mine = slice(dist.rank * N, (dist.rank + 1) * N)
  pol = update_once(worlds(r, mine), last[mine], dist)
  norm = RunningNorm(OBS)
  for t in range(T):  # each rank sees its worlds; the merged statistics must be the union's
    norm.update(r.obs[t, mine], dist)
  torch.save(
    {"policy": pol.state_dict(), "norm": norm.state_dict(), "info": pol.info}, pathlib.Path(out) / f"rank{dist.rank}.pt"
  )


@pytest.mark.slow
def test_two_ranks_apply_the_update_of_the_union_batch(tmp_path):
  distributed.spawn(_update_rank, 2, "cpu", str(tmp_path))
  ranks = [torch.load(tmp_path / f"rank{i}.pt") for i in range(2)]
  r = union_rollout()
  one = update_once(r, torch.linspace(-1, 1, 2 * N))
  single = one.state_dict()
  for k in ("loss", "approx_kl", "explained_variance"):  # the logged figures are the union batch's too
    assert ranks[0]["info"][k] == ranks[1]["info"][k] == pytest.approx(one.info[k], rel=1e-4, abs=1e-6), k
  for k, v in single.items():
    torch.testing.assert_close(ranks[0]["policy"][k], ranks[1]["policy"][k], rtol=0, atol=0)  # identical ranks
    torch.testing.assert_close(ranks[0]["policy"][k], v, rtol=1e-5, atol=1e-6)  # = one process, all worlds
  ref = RunningNorm(OBS)
  for t in range(T):
    ref.update(r.obs[t])
  for k, v in ref.state_dict().items():
    torch.testing.assert_close(ranks[0]["norm"][k], v, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(ranks[1]["norm"][k], v, rtol=1e-5, atol=1e-6)
  assert float(ranks[0]["norm"]["count"]) == T * 2 * N  # the global batch: both ranks' samples


def _train_rank(dist, log_dir: str) -> None:
  from catwarp.config import CaTConfig, EnvConfig, RunConfig
  from catwarp.env import Env
  from catwarp.runner import Runner
  from catwarp.tasks import make_task

  env = Env(make_task("cartpole"), EnvConfig(nworld=8, device="cpu", seed=dist.rank), CaTConfig())
  ppo = PPOConfig(horizon=8, minibatch_size=32, actor_hidden=(16,), critic_hidden=(16,))
  runner = Runner(env, ppo, RunConfig(max_iterations=3, log_dir=log_dir, run_name="run", console=False), dist=dist)
  history = runner.learn()
  state = {
    "policy": runner.policy.state_dict(),
    "c_max": runner.env.c_max.numpy(),
    "global_batch": runner.global_batch,
    "obs": runner.rollout.obs.clone(),
    "history": history,
  }
  torch.save(state, pathlib.Path(log_dir) / f"state{dist.rank}.pt")


@pytest.mark.slow
def test_two_rank_training_stays_in_step_and_only_rank_0_writes(tmp_path):
  distributed.spawn(_train_rank, 2, "cpu", str(tmp_path))
  s0, s1 = (torch.load(tmp_path / f"state{i}.pt", weights_only=False) for i in range(2))
  for k in s0["policy"]:
    torch.testing.assert_close(s0["policy"][k], s1["policy"][k], rtol=0, atol=0, msg=k)
  np.testing.assert_array_equal(s0["c_max"], s1["c_max"])  # max-reduced every step
  assert not torch.equal(s0["obs"], s1["obs"])  # each rank stepped its own worlds
  assert s0["global_batch"] == s1["global_batch"] == 2 * 8 * 8
  assert float(s0["policy"]["obs_norm.count"]) == 3 * 8 * 8 * 2  # iterations x horizon x worlds x ranks
  assert len(s0["history"]) == len(s1["history"]) == 3
  run = tmp_path / "run"
  assert (run / "model.pt").is_file() and (run / "config.json").is_file()
  assert len(list(run.glob("events.out.tfevents.*"))) == 1  # one TensorBoard writer: rank 0's
  saved = torch.load(run / "model.pt", weights_only=False)
  torch.testing.assert_close(saved["policy"]["actor.0.weight"], s0["policy"]["actor.0.weight"])


@pytest.mark.slow
def test_cli_gpus_flag_validates_and_runs_two_cpu_ranks(tmp_path):
  from catwarp.cli import main

  assert main(["train", "cartpole", "--gpus", "0"]) == 2
  args = ["train", "cartpole", "--gpus", "2", "--env.device", "cpu", "--env.nworld", "4", "--ppo.horizon", "4",
          "--ppo.minibatch-size", "8", "--run.max-iterations", "2", "--run.log-dir", str(tmp_path), "--run.no-console"]  # fmt: skip
  assert main(args) == 0
  (run,) = tmp_path.iterdir()
  config = json.loads((run / "config.json").read_text())
  assert config["gpus"] == 2 and (run / "model.pt").is_file()


@pytest.mark.slow
def test_two_ranks_start_from_the_same_loaded_actor(tmp_path):
  """--gpus 2 --run.init-actor RUN with a critic warm-up over the whole run: both ranks load RUN's
  actor, and the saved actor is RUN's bit for bit (the ranks' zeroed actor gradients reduce to 0)."""
  from catwarp.cli import main

  tiny = ["--env.device", "cpu", "--env.nworld", "4", "--ppo.horizon", "4", "--ppo.minibatch-size", "8",
          "--run.max-iterations", "2", "--run.log-dir", str(tmp_path), "--run.no-console"]  # fmt: skip
  assert main(["train", "cartpole", *tiny, "--run.run-name", "src"]) == 0
  assert main(["train", "cartpole", "--gpus", "2", *tiny, "--run.run-name", "ft", "--run.init-actor",
               str(tmp_path / "src"), "--ppo.critic-warmup-iterations", "2"]) == 0  # fmt: skip
  src, ft = (torch.load(tmp_path / name / "model.pt", weights_only=False) for name in ("src", "ft"))
  for k, v in src["policy"].items():
    if k.startswith(("actor.", "log_std")):
      torch.testing.assert_close(ft["policy"][k], v, rtol=0, atol=0, msg=k)
  assert not torch.equal(ft["policy"]["critic.0.weight"], src["policy"]["critic.0.weight"])
  assert ft["init_actor"]["task"] == "cartpole" and ft["config"]["gpus"] == 2


@pytest.mark.parametrize("n", [1, 3])
def test_single_rank_is_a_no_op(n):
  d = distributed.SINGLE
  t = torch.arange(float(n))
  assert d.all_reduce_(t.clone(), "max").equal(t) and d.broadcast_(t.clone()).equal(t) and not d.enabled


class _MarksTeardown:
  """Writes to its file when the interpreter's module teardown deletes it, which `leave` skips (the
  file is opened up front: at teardown, pathlib may be gone)."""

  def __init__(self, path: pathlib.Path):
    self.file = open(path, "w")  # noqa: SIM115

  def __del__(self):
    self.file.write("finalised")
    self.file.flush()


_PROBE = None


def _probe_rank(dist, out: str) -> None:
  import atexit

  global _PROBE
  folder = pathlib.Path(out)
  _PROBE = _MarksTeardown(folder / f"teardown{dist.rank}")
  atexit.register(lambda: (folder / f"atexit{dist.rank}").write_text("ran"))


def test_a_rank_that_finishes_cleanly_skips_the_teardown_that_aborted_ranks(tmp_path, monkeypatch):
  # A clean finish once went through the interpreter's teardown, which aborted a rank now and then
  # (exit -6, CI's scaling test). Both ranks must end 0, with atexit run and the teardown skipped.
  monkeypatch.delenv("CATWARP_CLEAN_EXIT", raising=False)
  distributed.spawn(_probe_rank, 2, "cpu", str(tmp_path))
  assert {p.name: p.read_text() for p in tmp_path.iterdir()} == {
    "atexit0": "ran", "atexit1": "ran", "teardown0": "", "teardown1": ""
  }  # fmt: skip


def test_leave_joins_threads_runs_atexit_flushes_and_exits_with_its_code(tmp_path):
  import subprocess
  import sys

  script = f"""
import atexit, pathlib, sys, threading, time
from catwarp.leave import leave
out = pathlib.Path({str(tmp_path)!r})
class Mark:
  def __init__(self):
    self.file = open(out / "teardown", "w")
  def __del__(self):
    self.file.write("finalised")
    self.file.flush()
mark = Mark()
atexit.register(lambda: (out / "atexit").write_text("ran"))
threading.Thread(target=lambda: (time.sleep(0.3), (out / "thread").write_text("joined"))).start()
sys.stdout.write("unflushed line without a newline")
leave(7)
"""
  p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
  assert p.returncode == 7, p.stderr
  assert p.stdout == "unflushed line without a newline"
  assert {f.name: f.read_text() for f in tmp_path.iterdir()} == {"atexit": "ran", "thread": "joined", "teardown": ""}
