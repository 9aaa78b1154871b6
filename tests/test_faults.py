"""Faults a training run must survive, on the CPU: signals to a training process."""

import os
import signal
import subprocess
import sys
import time

import pytest
import torch

TRAIN = [
  sys.executable, "-m", "catwarp.cli", "train", "--task", "cartpole", "--env.device", "cpu", "--env.nworld", "8",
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


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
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
