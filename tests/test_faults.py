"""Faults and bad input, on the CPU: signals to a training process, non-finite worlds, run folders,
resume, file problems and a table of bad options (each a one-line error and exit 2)."""

import math
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest
import torch

from tests.helpers import WALKING_G1

TRAIN = [
  sys.executable, "-m", "catwarp.cli", "train", "cartpole", "--env.device", "cpu", "--env.nworld", "8",
  "--ppo.horizon", "8", "--ppo.minibatch-size", "64", "--ppo.epochs", "1", "--run.max-iterations", "1000000",
  "--run.save-interval", "1000000",
]  # fmt: skip


def train_until(tmp_path, iteration: int) -> subprocess.Popen:
  """A training subprocess, returned once its console has printed `iteration`."""
  env = {**os.environ, "PYTHONUNBUFFERED": "1"}
  cmd = TRAIN + ["--run.log-dir", str(tmp_path), "--run.run-name", "run"]
  proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
  deadline = time.monotonic() + 240
  for line in proc.stdout:
    if line.startswith("it ") and int(line.split()[1]) >= iteration:
      return proc
    assert time.monotonic() < deadline, "training printed no iterations in time"
  raise AssertionError(f"training ended early: {proc.wait()} {proc.stderr.read()[-2000:]}")


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])  # SIGHUP: the terminal closed
def test_a_signal_finishes_the_iteration_saves_and_exits_non_zero(tmp_path, sig):
  # the save interval is never reached: the checkpoint can only come from the signal
  proc = train_until(tmp_path, 3)
  proc.send_signal(sig)
  proc.stdout.read()
  err = proc.stderr.read()
  assert proc.wait(timeout=120) == 128 + sig
  assert "Traceback" not in err
  lines = [ln for ln in err.splitlines() if ln.startswith("catwarp:")]
  assert lines[0].startswith(f"catwarp: {sig.name}: stopping after this iteration")
  assert lines[-1].startswith(f"catwarp: stopped by {sig.name} after iteration")
  payload = torch.load(tmp_path / "run" / "model.pt", weights_only=False)
  assert payload["iteration"] >= 3 and f"after iteration {payload['iteration']};" in lines[-1]
  assert len(payload["history"]) == payload["iteration"]  # every finished iteration is in it


def nan_injecting_runner(tmp_path, max_nan_fraction: float, dist=None, inject: bool = True):
  """A cart-pole runner whose world 5 of 128 gets a NaN position every 7th env step (with `inject`)."""
  import warp as wp

  from catwarp import distributed
  from catwarp.config import EnvConfig, PPOConfig, RunConfig
  from catwarp.env import Env
  from catwarp.runner import Runner
  from catwarp.tasks import make_task

  dist = dist or distributed.SINGLE
  env = Env(make_task("cartpole"), EnvConfig(nworld=128, device="cpu", seed=dist.rank))
  step, count = env.step, [0]

  def step_with_nan(actions=None):
    count[0] += 1
    if inject and count[0] % 7 == 0:
      wp.to_torch(env.d.qpos)[5, 0] = float("nan")
    step(actions)

  env.step = step_with_nan
  ppo = PPOConfig(horizon=16, minibatch_size=512, epochs=2, actor_hidden=(32,), critic_hidden=(32,))
  run = RunConfig(
    max_iterations=4, log_dir=str(tmp_path), run_name="nan", console=False, max_nan_fraction=max_nan_fraction
  )
  torch.manual_seed(0)
  return Runner(env, ppo, run, dist=dist)


def test_non_finite_worlds_are_reset_counted_and_left_out(tmp_path):
  # before containment, one NaN world in 128 reached the PPO loss and ended the run with a traceback
  history = nan_injecting_runner(tmp_path, max_nan_fraction=0.01).learn()
  assert len(history) == 4
  assert sum(r["nonfinite_worlds"] for r in history) >= 4 * 16 // 7 - 1
  for r in history:
    assert all(math.isfinite(r[k]) for k in ("loss", "value_loss", "reward", "delta", "approx_kl"))


def test_too_many_non_finite_worlds_stop_the_run_with_one_line(tmp_path):
  # it stops before any save: the line says that no checkpoint is there, not that one is kept
  with pytest.raises(FloatingPointError, match=r"world-steps had a non-finite state in iteration 1; stopping") as e:
    nan_injecting_runner(tmp_path, max_nan_fraction=1e-4).learn()
  assert str(e.value).endswith(f"(no checkpoint in {tmp_path / 'nan'}: the run stopped before its first save)")
  (tmp_path / "nan" / "model.pt").write_bytes(b"a checkpoint")
  from catwarp.checkpoints import kept_in

  assert kept_in(tmp_path / "nan") == f"last good checkpoint kept in {tmp_path / 'nan'}"


def test_a_log_folder_that_fails_mid_run_is_one_warning_and_training_goes_on(tmp_path, monkeypatch, capsys):
  import errno

  from torch.utils.tensorboard import SummaryWriter

  from catwarp.cli import main

  calls = [0]
  real = SummaryWriter.add_scalar

  def add_scalar(self, *a, **k):  # the disk fills up after the first iteration's figures
    calls[0] += 1
    if calls[0] > 40:
      raise OSError(errno.ENOSPC, "No space left on device")
    return real(self, *a, **k)

  monkeypatch.setattr(SummaryWriter, "add_scalar", add_scalar)
  args = CARTPOLE[:-2] + ["4", "--run.no-console", "--run.log-dir", str(tmp_path), "--run.run-name", "r"]
  assert main(args) == 0
  err = capsys.readouterr().err
  assert "Traceback" not in err
  warnings = [ln for ln in err.splitlines() if "TensorBoard logging" in ln]
  assert warnings == [
    f"catwarp: warning: TensorBoard logging in {tmp_path / 'r'} stopped (No space left on device); "
    "training goes on, the checkpoint keeps every iteration's figures"
  ]
  assert len(torch.load(tmp_path / "r" / "model.pt", weights_only=False)["history"]) == 4


def _nan_rank(dist, folder: str, max_nan_fraction: float) -> None:
  """One of two ranks; only rank 1's worlds turn non-finite. Saves what the rank ended with."""
  runner = nan_injecting_runner(pathlib.Path(folder), max_nan_fraction, dist, inject=dist.rank == 1)
  try:
    runner.learn()
    error = None
  except FloatingPointError as e:
    error = str(e)
  out = {"policy": runner.policy.state_dict(), "history": runner.history, "error": error}
  torch.save(out, pathlib.Path(folder) / f"rank{dist.rank}.pt")


@pytest.mark.slow
@pytest.mark.parametrize("max_nan_fraction", [0.01, 1e-4])
def test_non_finite_worlds_of_one_rank_are_contained_or_stop_every_rank(tmp_path, max_nan_fraction):
  from catwarp import distributed

  distributed.spawn(_nan_rank, 2, "cpu", str(tmp_path), max_nan_fraction)
  r0, r1 = (torch.load(tmp_path / f"rank{i}.pt", weights_only=False) for i in range(2))
  untimed = [[{k: v for k, v in h.items() if k not in TIMING} for h in r["history"]] for r in (r0, r1)]
  assert untimed[0] == untimed[1]  # global counts: the same rows, the same decisions
  for k in r0["policy"]:
    torch.testing.assert_close(r0["policy"][k], r1["policy"][k], rtol=0, atol=0)
  if max_nan_fraction == 0.01:  # contained: rank 1's non-finite worlds counted, the run goes on
    assert r0["error"] is None and r1["error"] is None and len(r0["history"]) == 4
    assert sum(h["nonfinite_worlds"] for h in r0["history"]) >= 4 * 16 // 7 - 1
    assert all(math.isfinite(h["loss"]) for h in r0["history"])
  else:  # too many: both ranks stop at the same iteration with the same line
    assert r0["error"] == r1["error"] and "non-finite state in iteration 1; stopping" in r0["error"]


@pytest.mark.slow
@pytest.mark.parametrize("how", ["Ctrl-C to the group", "SIGTERM to the spawner"])
def test_a_signal_stops_every_rank_of_a_two_rank_run_with_one_checkpoint(tmp_path, how):
  # Before: the spawner died of the KeyboardInterrupt and its ranks were left without a checkpoint,
  # and a SIGTERM that came during the ranks' stop-flag reduction was lost.
  env = {**os.environ, "PYTHONUNBUFFERED": "1"}
  cmd = TRAIN + ["--gpus", "2", "--run.log-dir", str(tmp_path), "--run.run-name", "run"]
  proc = subprocess.Popen(
    cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, start_new_session=True
  )
  for line in proc.stdout:
    if line.startswith("it ") and int(line.split()[1]) >= 3:
      break
  sig = signal.SIGINT if how.startswith("Ctrl-C") else signal.SIGTERM
  if sig == signal.SIGINT:
    os.killpg(proc.pid, sig)  # what a terminal does
  else:
    proc.send_signal(sig)  # what `kill PID` or a scheduler does
  try:
    out, err = proc.communicate(timeout=120)
  except subprocess.TimeoutExpired:
    os.killpg(proc.pid, signal.SIGKILL)
    raise
  assert proc.returncode == 128 + sig and "Traceback" not in err
  assert "terminate called" not in err  # no rank aborted in its teardown (it did 1 time in 5)
  lines = [ln for ln in err.splitlines() if ln.startswith("catwarp:")]
  assert lines[0].startswith(f"catwarp: {sig.name}: stopping after this iteration") and len(lines) == 2
  payload = torch.load(tmp_path / "run" / "model.pt", weights_only=False)
  assert payload["iteration"] >= 3 and lines[-1].startswith(
    f"catwarp: stopped by {sig.name} after iteration {payload['iteration']};"
  )
  assert len(payload["history"]) == payload["iteration"] and payload["config"]["gpus"] == 2


CARTPOLE = ["train", "cartpole", "--env.device", "cpu", "--env.nworld", "4", "--ppo.horizon", "4",
            "--ppo.minibatch-size", "8", "--ppo.epochs", "1", "--run.max-iterations", "1", "--run.no-console"]  # fmt: skip


def test_a_run_folder_is_owned_by_its_run(tmp_path, capsys, monkeypatch):
  from catwarp.checkpoints import RunLock, run_dir
  from catwarp.cli import main

  args = CARTPOLE + ["--run.log-dir", str(tmp_path), "--run.run-name", "r"]
  assert main(args) == 0
  before = (tmp_path / "r" / "model.pt").read_bytes()
  capsys.readouterr()
  assert main(args) == 2  # a second training into it is refused before any work, and nothing changes
  err = capsys.readouterr().err.strip()
  assert len(err.splitlines()) == 1 and "already holds a run: --run.resume" in err
  assert (tmp_path / "r" / "model.pt").read_bytes() == before
  assert main(args + ["--run.overwrite"]) == 0  # unless asked for
  assert len(list((tmp_path / "r").glob("events.out.tfevents.*"))) == 1  # the old run's curves went
  lock = RunLock(tmp_path / "busy")  # a folder another training writes to is refused, overwrite or not
  try:
    capsys.readouterr()
    assert main(CARTPOLE + ["--run.log-dir", str(tmp_path), "--run.run-name", "busy", "--run.overwrite"]) == 2
    assert "another training is writing to" in capsys.readouterr().err
  finally:
    lock.close()
  # generated names never land in an existing folder
  import catwarp.runner
  from catwarp.config import RunConfig

  monkeypatch.setattr(catwarp.runner.time, "strftime", lambda fmt: "20261216-120000")  # two runs in one second
  cfg = RunConfig(log_dir=str(tmp_path))
  first = run_dir(cfg, "t")
  first.mkdir()
  assert first.name == "t-20261216-120000" and run_dir(cfg, "t").name == "t-20261216-120000-2"


def test_resume_takes_the_runs_own_settings_and_overrides_only_what_is_named(tmp_path, capsys):
  import json

  from catwarp.cli import main
  from catwarp.resume import named_options

  assert named_options(["train", "--ppo.lr", "1e-3", "--run.no-console", "--env.nworld=8", "--gpus", "1"]) == {
    "ppo.lr", "run.console", "env.nworld", "gpus"
  }  # fmt: skip
  run = tmp_path / "r"
  assert (
    main(
      CARTPOLE + ["--ppo.lr", "1e-3", "--cartpole.x-lim", "0.4", "--run.log-dir", str(tmp_path), "--run.run-name", "r"]
    )
    == 0
  )
  capsys.readouterr()
  # a plain resume would have trained 4096 worlds at lr 3e-4 with the default cart-pole
  assert main(["train", "--run.resume", str(run), "--run.max-iterations", "2", "--ppo.epochs", "2"]) == 0
  err = capsys.readouterr().err
  # the notice names options as typed, and that extending the finished run moves its progress back
  assert (
    f"resuming {run} at iteration 1 with its own settings; overridden: --ppo.epochs 2, --run.max-iterations 2; "
    "the new limits move training progress back from 1.00 to 0.50 (curricula follow it; --run.progress-floor holds it)"
  ) in err
  cfg = json.loads((run / "config.json").read_text())
  assert cfg["task"] == "cartpole" and cfg["env"]["nworld"] == 4 and cfg["env"]["device"] == "cpu"
  assert cfg["ppo"]["lr"] == 1e-3 and cfg["ppo"]["epochs"] == 2 and cfg["cartpole"]["x_lim"] == 0.4
  assert torch.load(run / "model.pt", weights_only=False)["iteration"] == 2
  # a run at its limit says so and exits non-zero; another task does not fit
  assert main(["train", "--run.resume", str(run)]) == 2
  assert "already reached its limit (--run.max-iterations 2; it is at iteration 2" in capsys.readouterr().err
  assert main(["train", "g1-flat", "--run.resume", str(run), "--run.max-iterations", "3"]) == 2
  assert "catwarp train g1-flat does not fit the resumed run, a cartpole run" in capsys.readouterr().err


def test_a_progress_floor_holds_a_resumed_runs_curricula_at_their_end(tmp_path, capsys):
  """--run.progress-floor 1 on a finished run resumed with a larger budget: its iterations train at
  progress 1 (p_max and the curricula as the run ended) and no notice says progress moved back; a
  floor outside [0, 1] is one line naming the option."""
  from catwarp.cli import main

  run = tmp_path / "r"
  assert main(CARTPOLE + ["--run.max-iterations", "2", "--run.log-dir", str(tmp_path), "--run.run-name", "r"]) == 0
  before = torch.load(run / "model.pt", weights_only=False)["history"]
  assert [h["progress"] for h in before] == [0.5, 1.0]
  capsys.readouterr()
  assert main(["train", "--run.resume", str(run), "--run.max-iterations", "4", "--run.progress-floor", "1"]) == 0
  err = capsys.readouterr().err
  assert "overridden: --run.max-iterations 4, --run.progress-floor 1.0" in err and "moves training progress" not in err
  after = torch.load(run / "model.pt", weights_only=False)
  assert [h["progress"] for h in after["history"]] == [0.5, 1.0, 1.0, 1.0]
  assert after["config"]["run"]["progress_floor"] == 1.0
  # without the floor it would have gone on at 0.75 (3/4); the floor is one of the run's settings, so
  # a later resume with a larger budget keeps it
  assert main(["train", "--run.resume", str(run), "--run.max-iterations", "8"]) == 0
  assert "moves training progress back" not in capsys.readouterr().err
  assert [h["progress"] for h in torch.load(run / "model.pt", weights_only=False)["history"]][4:] == [1.0] * 4
  assert main(CARTPOLE + ["--run.progress-floor", "1.5", "--run.log-dir", str(tmp_path)]) == 2
  assert "--run.progress-floor must lie in [0, 1], got 1.5" in capsys.readouterr().err


TIMING = {"elapsed_s", "warmup_s", "env_steps_per_s", "collect_s", "update_s"}


def test_resume_continues_exactly_as_the_uninterrupted_run(tmp_path, monkeypatch, capsys):
  from catwarp import runner as runner_mod
  from catwarp.cli import main

  args = ["train", "cartpole", "--env.device", "cpu", "--env.nworld", "8", "--ppo.horizon", "8",
          "--ppo.minibatch-size", "32", "--ppo.epochs", "2", "--run.max-iterations", "6"]  # fmt: skip

  def run(name: str, stop_at: int | None = None) -> pathlib.Path:
    stop_asked = runner_mod.Runner._stop_asked
    if stop_at is not None:  # as if Ctrl-C came during iteration stop_at

      def stop_there(self, stop):
        if self.iteration == stop_at:
          stop.signum = signal.SIGINT
        return stop_asked(self, stop)

      monkeypatch.setattr(runner_mod.Runner, "_stop_asked", stop_there)
    code = main(args + ["--run.log-dir", str(tmp_path), "--run.run-name", name])
    monkeypatch.setattr(runner_mod.Runner, "_stop_asked", stop_asked)
    assert code == (0 if stop_at is None else 130)
    return tmp_path / name

  def figures(folder: pathlib.Path):
    payload = torch.load(folder / "model.pt", weights_only=False)
    rows = [{k: v for k, v in h.items() if k not in TIMING} for h in payload["history"]]
    return rows, payload["policy"], payload["optimizer"]

  straight = figures(run("straight"))
  resumed = run("resumed", stop_at=3)
  assert torch.load(resumed / "model.pt", weights_only=False)["iteration"] == 3
  assert torch.load(resumed / runner_mod.STATE_FILE, weights_only=False)["iteration"] == 3
  assert main(["train", "--run.resume", str(resumed)]) == 0
  rows, policy, optimizer = figures(resumed)
  assert len(rows) == 6 and rows == straight[0]  # every logged number of every iteration, exactly
  assert all(torch.equal(policy[k], straight[1][k]) for k in policy)
  assert all(torch.equal(a, b) for a, b in zip(optimizer["state"][0].values(), straight[2]["state"][0].values()))
  # without state.pt the worlds restart from fresh resets, which is said, and the numbers differ
  fresh = run("fresh", stop_at=3)
  (fresh / runner_mod.STATE_FILE).unlink()
  capsys.readouterr()
  assert main(["train", "--run.resume", str(fresh)]) == 0
  assert "resuming with fresh worlds: no state.pt beside the checkpoint" in capsys.readouterr().err
  rows = figures(fresh)[0]
  assert rows[:3] == straight[0][:3] and rows[3:] != straight[0][3:]


def test_a_full_disk_at_a_save_keeps_the_last_checkpoint_and_the_run(tmp_path, monkeypatch, capsys):
  import errno

  from catwarp import runner as runner_mod
  from catwarp.cli import main

  real = runner_mod.save_checkpoint

  def fill_at(*iterations):
    def save(path, payload):  # the disk is full at these iterations (the real writer's clean-up: below)
      if payload["iteration"] in iterations:
        raise OSError(errno.ENOSPC, "No space left on device")
      return real(path, payload)

    monkeypatch.setattr(runner_mod, "save_checkpoint", save)

  args = CARTPOLE[:-2] + ["5", "--run.no-console", "--run.save-interval", "2", "--run.log-dir", str(tmp_path)]
  fill_at(4)  # a periodic save fails: one warning, training goes on, the next save succeeds
  assert main(args + ["--run.run-name", "periodic"]) == 0
  err = capsys.readouterr().err
  assert "catwarp: warning: could not write the checkpoint of iteration 4" in err and "No space left on device" in err
  assert "the checkpoint of iteration 2 is kept; training goes on" in err
  assert torch.load(tmp_path / "periodic" / "model.pt", weights_only=False)["iteration"] == 5
  fill_at(5)  # the final save fails: one line, exit 2, the iteration-4 checkpoint intact
  assert main(args + ["--run.run-name", "final"]) == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert err == [
    f"catwarp: error: could not write the checkpoint of iteration 5 in {tmp_path / 'final'} (No space left on device); the checkpoint of iteration 4 is kept"
  ]
  assert torch.load(tmp_path / "final" / "model.pt", weights_only=False)["iteration"] == 4
  # the real writer leaves neither a partial file nor a changed target when torch.save fails
  monkeypatch.setattr(runner_mod, "save_checkpoint", real)

  def torch_save_fails(obj, f):
    pathlib.Path(f).write_bytes(b"partial")
    raise OSError(errno.ENOSPC, "No space left on device")

  monkeypatch.setattr(runner_mod.torch, "save", torch_save_fails)
  before = (tmp_path / "final" / "model.pt").read_bytes()
  with pytest.raises(OSError):
    real(tmp_path / "final" / "model.pt", {"iteration": 6})
  assert (tmp_path / "final" / "model.pt").read_bytes() == before
  assert not [q.name for q in (tmp_path / "final").iterdir() if ".tmp" in q.name]  # no partial file left


BAD_INPUT = [
  # (arguments, what the one line must say)
  (["--ppo.clip", "-0.1"], "--ppo.clip must be > 0, got -0.1"),
  (["--ppo.lr", "nan"], "--ppo.lr must be finite, got nan"),
  (["--ppo.actor-hidden", "64", "0"], "--ppo.actor-hidden must be layer widths >= 1, got (64, 0)"),
  (["--ppo.value-clip", "0"], "--ppo.value-clip must be > 0 (or None), got 0.0"),
  (["--ppo.entropy-coef", "-1"], "--ppo.entropy-coef must be >= 0, got -1.0"),
  (["--env.episode-length-s", "1e12"], "--env.episode-length-s must lie in (0, 1e5] s, got 1000000000000.0"),
  (["--env.seed", "-3"], "--env.seed must lie in [0, 2147483647], got -3"),
  (["--env.compile-workers", "-1"], "--env.compile-workers must lie in [0, 256], got -1"),
  (["--cat.tau", "1.0"], "--cat.tau must lie in [0, 1), got 1.0"),
  (["--run.max-nan-fraction", "2"], "--run.max-nan-fraction must lie in [0, 1], got 2.0"),
  (["--run.max-time-s", "inf"], "--run.max-time-s must be finite, got inf"),
  (["--env.device", "tpu"], "--env.device must be cpu, cuda or cuda:N, got 'tpu'"),
  (["--cartpole.x-lim", "-1"], "--cartpole.x-lim must be > 0, got -1.0"),
  (["--cartpole.fall-angle", "3"], "--cartpole.fall-angle must lie in (0, pi/2), got 3.0"),
  (
    ["g1-flat", "--velocity.command-lo", "2", "0", "0"],
    "--velocity.command-lo must be 3 values <= --velocity.command-hi",
  ),
  (["g1-flat", "--velocity.joint-noise", "-0.1"], "--velocity.joint-noise must be >= 0, got -0.1"),
  (
    ["g1-flat", "--velocity.single-axis-fraction", "1.5"],
    "--velocity.single-axis-fraction must lie in [0, 1], got 1.5",
  ),
  (["g1-flat", "--robot.timestep", "0"], "--robot.timestep must be > 0, got 0.0"),
  (
    ["g1-rough", "--terrain.resolution", "0.3"],
    "--terrain.resolution must divide --terrain.tile-size into 2 to 1000 cells",
  ),
  (
    ["g1-rough", "--randomize.friction", "1", "0.5"],
    "--randomize.friction must be (lo, hi) with lo <= hi, got (1.0, 0.5)",
  ),
  (["g1-rough", "--pushes.interval-s", "0"], "--pushes.interval-s must be > 0, got 0.0"),
  (["g1-rough", "--terrain.slope-lo", "0.5"], "--terrain.slope-hi must be >= --terrain.slope-lo, got 0.3"),
  (["g1-rough", "--curriculum.max-init-level", "-1"], "--curriculum.max-init-level must be >= 0, got -1"),
  (["g1-rough", "--observation.scan-resolution", "0"], "--observation.scan-resolution must be > 0, got 0.0"),
  (["g1-flat", "--terrain.levels", "3"], "--terrain.levels is an option of the g1-rough task, not of g1-flat"),
  (["--velocity.h-min", "0.3"], "--velocity.h-min is an option of the g1-flat task, not of cartpole"),
  (["g1-flat", "--cartpole.x-lim", "0.3"], "--cartpole.x-lim is an option of the cartpole task, not of g1-flat"),
  (["--task", "g1-flat"], "the task is a subcommand: catwarp train g1-flat [OPTIONS]"),
  # what tyro rejects, worded from its parse-error events (the option first)
  (["--env.nworld", "x"], "--env.nworld: invalid literal for int() with base 10: 'x'"),
  (["g1-flat", "--velocity.command-lo", "1", "2"], "--velocity.command-lo needs 3 values (FLOAT FLOAT FLOAT)"),
  (["--gpus"], "--gpus needs a value"),
  (
    ["g1-rough", "--pushes.mode", "sometimes"],
    "--pushes.mode must be one of off, schedule, bernoulli, got 'sometimes'",
  ),
  (["--no-such-option", "1"], "unrecognized options: --no-such-option, 1 (catwarp train cartpole --help lists them)"),
  (
    ["no-such-task"],
    "name the task: catwarp train TASK [OPTIONS], got 'no-such-task'; known tasks: g1-flat, g1-rough, solo12-flat, g1-box, cartpole",
  ),
]


@pytest.mark.parametrize("args, says", BAD_INPUT, ids=[" ".join(a[:2]) for a, _ in BAD_INPUT])
def test_bad_input_gives_one_line_naming_the_option_and_exit_2(tmp_path, capsys, args, says):
  """Each case's arguments follow `train cartpole` and tiny CPU options, or take the place of
  `cartpole` where they start with a task name or `--task`."""
  from catwarp.cli import main

  if args[0].startswith("--") and args[0] != "--task":
    argv = CARTPOLE + ["--run.log-dir", str(tmp_path)] + args
  else:
    argv = ["train"] + args + CARTPOLE[2:] + ["--run.log-dir", str(tmp_path)]
  assert main(argv) == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and err[0].startswith("catwarp: error: ") and says in err[0], err
  assert not any(tmp_path.iterdir())  # refused before any work


EVAL_BAD_INPUT = [
  (["--command", "nan", "0", "0"], "--command must be finite, got (nan, 0.0, 0.0)"),
  (["--duration-s", "nan"], "--duration-s must be a finite number > 0, got nan"),
  (["--trials", "10000000000"], "--trials must lie in [1, 1000000], got 10000000000"),
  (["--suite", "--suite-config.seed", "-1"], "--suite-config.seed must lie in [0, 2147483647], got -1"),
  (["--device", "tpu"], "--device must be cpu, cuda or cuda:N, got 'tpu'"),
]


@pytest.mark.parametrize(
  "args, says", EVAL_BAD_INPUT, ids=[a[0] if a[0] != "--suite" else a[1] for a, _ in EVAL_BAD_INPUT]
)
def test_eval_bad_input_names_its_own_option(tmp_path, capsys, args, says):
  from catwarp.cli import main

  t0 = time.perf_counter()
  assert main(["eval", "--checkpoint", str(WALKING_G1), "--output", str(tmp_path / "e.json"), *args]) == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert err == [f"catwarp: error: {says}"], err
  assert time.perf_counter() - t0 < 10 and not any(tmp_path.iterdir())  # before any env is built


def test_eval_refuses_a_duration_shorter_than_one_policy_step(capsys):
  from catwarp.cli import main

  ckpt = WALKING_G1
  assert (
    main(
      [
        "eval",
        "--checkpoint",
        str(ckpt),
        "--trials",
        "1",
        "--duration-s",
        "0.001",
        "--device",
        "cpu",
        "--output",
        "/dev/null",
      ]
    )
    == 2
  )
  assert "shorter than one policy step" in capsys.readouterr().err


CKPT = WALKING_G1


def test_file_problems_are_one_line_errors_before_any_work(tmp_path, capsys, monkeypatch):
  import errno
  import json

  import catwarp.records
  from catwarp.cli import main

  a_file = tmp_path / "file"
  a_file.write_text("")
  cases = [
    (CARTPOLE + ["--run.log-dir", str(a_file)], "--run.log-dir"),  # a log dir that is a file
    (["eval", "--checkpoint", str(CKPT), "--output", str(tmp_path)], "is a folder; name a file"),
    (["eval", "--checkpoint", str(CKPT), "--output", str(a_file / "eval.json")], "--output"),
    (["bench", "throughput", "--device", "cpu", "--out", str(a_file / "tp.json")], "--out"),
  ]
  for argv, says in cases:
    t0 = time.perf_counter()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0], (argv, err)
    assert time.perf_counter() - t0 < 10  # refused before building an env
  # an evaluation refused after its output was checked (a duration shorter than a policy step) leaves
  # no folder where the result would have gone
  monkeypatch.chdir(tmp_path)
  assert main(["eval", "--checkpoint", str(CKPT), "--duration-s", "0.001", "--device", "cpu"]) == 2
  assert "--duration-s" in capsys.readouterr().err and not (tmp_path / "runs").exists()
  deep = tmp_path / "a" / "b" / "eval.json"
  assert (
    main(["eval", "--checkpoint", str(CKPT), "--output", str(deep), "--duration-s", "0.001", "--device", "cpu"]) == 2
  )
  assert not (tmp_path / "a").exists()

  # a finished evaluation whose file cannot be written prints its result instead of losing it
  def full_disk(path, payload):
    raise OSError(errno.ENOSPC, "No space left on device")

  monkeypatch.setattr(catwarp.records, "write_json", full_disk)
  out = tmp_path / "eval.json"
  assert (
    main(
      [
        "eval",
        "--checkpoint",
        str(CKPT),
        "--trials",
        "1",
        "--duration-s",
        "0.1",
        "--device",
        "cpu",
        "--output",
        str(out),
      ]
    )
    == 2
  )
  captured = capsys.readouterr()
  assert json.loads(captured.out)["trials"] == 1 and not out.exists()
  assert captured.err.strip().endswith("the result could not be written (No space left on device); it is printed above")
  monkeypatch.undo()
  # by default eval writes under runs/, not beside the checkpoint in the repository
  monkeypatch.chdir(tmp_path)
  assert main(["eval", "--checkpoint", str(CKPT), "--trials", "1", "--duration-s", "0.1", "--device", "cpu"]) == 0
  assert (tmp_path / "runs/eval/g1_flat_walking/eval.json").is_file()
  assert not (CKPT.parent / "eval.json").exists()


def test_checkpoints_that_do_not_fit_give_one_line(tmp_path, capsys):
  from catwarp.cli import main

  good = torch.load(CKPT, map_location="cpu", weights_only=False)
  truncated = tmp_path / "truncated.pt"
  truncated.write_bytes(CKPT.read_bytes()[:100_000])
  cases = {"truncated": (truncated, "cannot be read")}

  def variant(name, change, says):
    payload = {**good, "config": {k: dict(v) if isinstance(v, dict) else v for k, v in good["config"].items()}}
    payload["policy"] = dict(good["policy"])
    change(payload)
    path = tmp_path / f"{name}.pt"
    torch.save(payload, path)
    cases[name] = (path, says)

  torch.save(torch.zeros(3), tmp_path / "foreign.pt")
  cases["foreign"] = (tmp_path / "foreign.pt", "is not a catwarp checkpoint")
  variant("version", lambda p: p.update(version=7), "is of version 7; this catwarp reads versions 1, 2, 3")
  variant("missing", lambda p: p.pop("policy"), "lacks policy")
  variant(
    "shape", lambda p: p["policy"].update({"actor.0.weight": torch.zeros(3, 3)}), "size mismatch for actor.0.weight"
  )
  variant("field", lambda p: p["config"]["env"].update(warp_speed=9), "its config does not fit this catwarp (")
  for name, (path, says) in cases.items():
    assert main(["eval", "--checkpoint", str(path), "--trials", "1", "--duration-s", "0.1", "--device", "cpu",
                 "--output", str(tmp_path / "e.json")]) == 2, name  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0], (name, err)


@pytest.mark.slow
def test_kill_9_loses_at_most_the_iterations_since_the_last_checkpoint(tmp_path):
  from catwarp.cli import main

  env = {**os.environ, "PYTHONUNBUFFERED": "1"}
  cmd = [*TRAIN[:-1], "2", "--run.log-dir", str(tmp_path), "--run.run-name", "run"]  # a checkpoint every 2 iterations
  proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
  for line in proc.stdout:
    if line.startswith("it ") and int(line.split()[1]) >= 5:
      break
  proc.kill()  # SIGKILL: no handler runs
  proc.wait(timeout=60)
  saved = torch.load(tmp_path / "run" / "model.pt", weights_only=False)
  assert saved["iteration"] >= 4 and saved["iteration"] % 2 == 0 and len(saved["history"]) == saved["iteration"]
  # the lock died with the process: the run resumes where its checkpoint stands
  n = saved["iteration"]
  assert main(["train", "--run.resume", str(tmp_path / "run"), "--run.max-iterations", str(n + 2)]) == 0
  resumed = torch.load(tmp_path / "run" / "model.pt", weights_only=False)
  assert resumed["iteration"] == n + 2 and [h["iteration"] for h in resumed["history"]] == list(range(1, n + 3))


def test_the_console_says_what_runs_and_what_its_figures_mean(tmp_path, capsys):
  import dataclasses

  from catwarp.cli import TRAIN, _announce, main
  from catwarp.config import EnvConfig

  args = [a for a in CARTPOLE if a != "--run.no-console"]
  assert main(args + ["--run.log-dir", str(tmp_path)]) == 0
  out = capsys.readouterr().out.splitlines()
  assert out[0].startswith("catwarp: training cartpole with 4 worlds x 1 rank(s) on cpu; compiling kernels")
  legend = next(ln for ln in out if ln.startswith("legend:"))
  assert "per 100 world-steps" in legend and "cp cart_position" in legend
  assert any(ln.startswith("it ") and "viol/100 cp=" in ln for ln in out)
  train = TRAIN["cartpole"]()  # GPU-sized defaults on the CPU: a warning with the expected time per iteration
  _announce(train, dataclasses.replace(EnvConfig(), device="cpu"), 1)
  err = capsys.readouterr().err
  assert "warning: 4096 worlds on the CPU take about 49 s per iteration (~2k env-steps/s on 2 cores)" in err


def test_a_json_record_that_cannot_be_written_leaves_no_temporary_file(tmp_path, monkeypatch):
  import errno

  from catwarp.records import write_json

  def full_disk(self, text, *args, **kwargs):
    open(self, "w").close()  # what a full disk leaves: the file opened, nothing in it
    raise OSError(errno.ENOSPC, "No space left on device")

  monkeypatch.setattr(pathlib.Path, "write_text", full_disk)
  with pytest.raises(OSError, match="No space left"):
    write_json(tmp_path / "eval.json", {"trials": 1})
  monkeypatch.undo()
  assert list(tmp_path.iterdir()) == []
