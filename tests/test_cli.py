"""`catwarp train`, `--resume` and `catwarp eval` on the CPU, and their errors for bad input."""

import dataclasses
import json
import os
import subprocess
import sys

import pytest
import torch

from catwarp.cli import main
from catwarp.config import RunConfig

TINY = ["--env.nworld", "4", "--env.device", "cpu", "--ppo.horizon", "4", "--ppo.minibatch-size", "8",
        "--ppo.epochs", "1", "--ppo.actor-hidden", "16", "--ppo.critic-hidden", "16", "--run.no-console"]  # fmt: skip


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
  out = tmp_path_factory.mktemp("runs")
  code = main(
    ["train", "g1-flat", *TINY, "--run.max-iterations", "2", "--run.log-dir", str(out), "--run.run-name", "a"]
  )
  assert code == 0
  return out / "a"


def test_train_writes_checkpoint_logs_and_config(trained):
  ckpt = torch.load(trained / "model.pt", weights_only=False)
  assert ckpt["iteration"] == 2 and ckpt["task"] == "g1-flat" and len(ckpt["history"]) == 2
  assert {"velocity", "robot"} <= set(ckpt["config"]) and "cartpole" not in ckpt["config"]  # its own sections
  assert ckpt["num_obs"] == 49 and ckpt["num_actions"] == 12
  assert ckpt["bookkeeping_s"] > 0  # the logging between iterations, apart from the training clock
  assert json.loads((trained / "config.json").read_text())["env"]["nworld"] == 4
  assert any(p.name.startswith("events.out.tfevents") for p in trained.iterdir())
  assert not any(p.name.startswith(".model.pt.tmp") for p in trained.iterdir())  # atomic write leaves no temp file
  row = ckpt["history"][-1]
  for key in ("env_steps_per_s", "reward", "track_err", "delta", "violation/gait", "approx_kl"):
    assert key in row


def test_resume_continues_the_run(trained):
  before = torch.load(trained / "model.pt", weights_only=False)
  code = main(["train", "g1-flat", *TINY, "--run.max-iterations", "3", "--run.resume", str(trained)])
  assert code == 0
  after = torch.load(trained / "model.pt", weights_only=False)
  assert after["iteration"] == 3 and len(after["history"]) == 3
  assert after["bookkeeping_s"] > before["bookkeeping_s"]  # carried over and added to
  assert [(h["iteration"], h["reward"]) for h in after["history"][:2]] == [
    (h["iteration"], h["reward"]) for h in before["history"]
  ]
  assert not torch.equal(after["policy"]["actor.0.weight"], before["policy"]["actor.0.weight"])


def test_a_kept_checkpoint_lacks_adam_only_and_still_evaluates_and_resumes(trained, tmp_path, capsys):
  """bench/keep_checkpoint.py: what a results folder commits. It drops Adam's moments alone; a resume
  of it goes on from its iteration with a fresh Adam, and it evaluates as the full one does."""
  from tests.helpers import bench_module

  keep = bench_module("keep_checkpoint")
  full = torch.load(trained / "model.pt", weights_only=False)
  (tmp_path / "kept").mkdir()
  assert keep.main([str(trained), str(tmp_path / "kept" / "model.pt")]) == 0
  kept = torch.load(tmp_path / "kept" / "model.pt", weights_only=False)
  assert kept["optimizer"] is None and full["optimizer"]["state"]
  assert set(kept) == set(full) and kept["lr"] == full["lr"] and kept["iteration"] == full["iteration"]
  assert [h["reward"] for h in kept["history"]] == [h["reward"] for h in full["history"]]
  for k, v in full["policy"].items():
    assert torch.equal(kept["policy"][k], v), k
  assert (tmp_path / "kept" / "model.pt").stat().st_size < 0.8 * (trained / "model.pt").stat().st_size
  out = tmp_path / "eval.json"
  assert main(["eval", "--checkpoint", str(tmp_path / "kept"), "--trials", "2", "--duration-s", "0.2", "--device", "cpu",
               "--output", str(out)]) == 0  # fmt: skip
  assert 0.0 <= json.loads(out.read_text())["falls"] <= 1.0
  capsys.readouterr()
  n = full["iteration"] + 1
  code = main(["train", "g1-flat", *TINY, "--run.max-iterations", str(n), "--run.resume", str(tmp_path / "kept")])
  assert code == 0
  assert "keeps no optimizer state: Adam starts afresh" in capsys.readouterr().err
  after = torch.load(tmp_path / "kept" / "model.pt", weights_only=False)
  assert after["iteration"] == n and len(after["history"]) == n and after["optimizer"]["state"]
  assert not torch.equal(after["policy"]["actor.0.weight"], full["policy"]["actor.0.weight"])
  assert keep.main([str(tmp_path / "none"), str(tmp_path / "x.pt")]) == 2
  assert "does not exist" in capsys.readouterr().err
  rows = [{"iteration": float(i + 1)} for i in range(30)]
  assert [h["iteration"] for h in keep.thinned(rows, 7)] == [*range(1, 11), 14.0, 21.0, 28.0, 30.0]
  assert keep.thinned(rows, 1) == rows
  assert keep.main([str(trained), str(tmp_path / "thin.pt"), "--history-every", "2"]) == 0
  thin = torch.load(tmp_path / "thin.pt", weights_only=False)
  want = [h["iteration"] for h in full["history"] if h["iteration"] <= 10 or h["iteration"] % 2 == 0]
  want += [] if want[-1] == full["history"][-1]["iteration"] else [full["history"][-1]["iteration"]]
  assert [h["iteration"] for h in thin["history"]] == want and thin["optimizer"] is None
  capsys.readouterr()
  assert keep.main([str(trained), str(tmp_path / "x.pt"), "--history-every", "0"]) == 2
  assert "--history-every must be >= 1" in capsys.readouterr().err


def test_a_resume_with_other_network_sizes_names_the_tensor_and_the_options(trained, capsys):
  args = [
    "train",
    "g1-flat",
    *TINY,
    "--ppo.actor-hidden",
    "32",
    "--run.max-iterations",
    "9",
    "--run.resume",
    str(trained),
  ]
  assert main(args) == 2
  err = capsys.readouterr().err.strip().splitlines()  # the resume notice, then the error
  assert len(err) == 2 and err[1].endswith(
    "has other network sizes: actor.0.weight is (16, 49) there and (32, 49) here "
    "(--ppo.actor-hidden, --ppo.critic-hidden must be the run's)"
  ), err


def test_eval_accepts_the_checkpoint(trained, tmp_path):
  out = tmp_path / "eval.json"
  code = main(
    [
      "eval",
      "--checkpoint",
      str(trained / "model.pt"),
      "--trials",
      "3",
      "--duration-s",
      "0.5",
      "--device",
      "cpu",
      "--output",
      str(out),
    ]
  )
  assert code == 0
  result = json.loads(out.read_text())
  assert result["trials"] == 3 and result["duration_s"] == pytest.approx(0.5)
  assert 0.0 <= result["metrics"]["track_lin"] <= 1.0 and 0.0 <= result["falls"] <= 1.0
  assert set(result["violation_rate"]) >= {"joint_upper", "gait", "clearance", "tilt"}


def test_checkpoint_from_before_the_accel_section_still_loads_and_resumes(trained, tmp_path):
  """Runs made before the accel section kept its switches in ppo (and, older still, one cuda_graphs
  flag and a boolean compile): they evaluate, and a resume takes those switches as its accel."""
  from catwarp.cli import TRAIN
  from catwarp.config import AccelConfig
  from catwarp.evaluate import env_and_policy_from_checkpoint
  from catwarp.resume import resumed

  ckpt = torch.load(trained / "model.pt", weights_only=False)
  accel = ckpt["config"].pop("accel")
  assert accel == dataclasses.asdict(AccelConfig())
  ppo = ckpt["config"]["ppo"]
  ppo.update(accel, fused_adam=False)
  torch.save(ckpt, tmp_path / "split.pt")
  del ppo["cuda_graph_update"], ppo["cuda_graph_rollout"]
  ppo.update(cuda_graphs=False, compile=True)
  torch.save(ckpt, tmp_path / "model.pt")
  _, policy = env_and_policy_from_checkpoint(str(tmp_path / "model.pt"), nworld=1, device="cpu")
  torch.testing.assert_close(policy.state_dict()["actor.0.weight"], ckpt["policy"]["actor.0.weight"])
  task = ckpt["task"]
  for name, want in (
    ("split.pt", AccelConfig(fused_adam=False)),
    ("model.pt", AccelConfig(compile="on", cuda_graph_update=False, cuda_graph_rollout=False, fused_adam=False)),
  ):
    argv = ["--run.resume", str(tmp_path / name), "--run.max-iterations", "99"]
    args = resumed(TRAIN[task](run=RunConfig(resume=str(tmp_path / name), max_iterations=99)), argv)
    assert args.accel == want, name
    assert "fused_adam" not in dataclasses.asdict(args.ppo)


@pytest.mark.slow
def test_a_cartpole_checkpoint_evaluates_with_its_own_config(tmp_path):
  from catwarp.checkpoints import CHECKPOINT_VERSION
  from catwarp.evaluate import env_and_policy_from_checkpoint

  assert (
    main(
      [
        "train",
        "cartpole",
        *TINY,
        "--cartpole.x-lim",
        "0.4",
        "--run.max-iterations",
        "1",
        "--run.log-dir",
        str(tmp_path),
        "--run.run-name",
        "c",
      ]
    )
    == 0
  )
  ckpt = torch.load(tmp_path / "c" / "model.pt", weights_only=False)
  assert ckpt["version"] == CHECKPOINT_VERSION and ckpt["task"] == "cartpole"
  assert "cartpole" in ckpt["config"] and "velocity" not in ckpt["config"] and "robot" not in ckpt["config"]
  env, _ = env_and_policy_from_checkpoint(str(tmp_path / "c"), nworld=2, device="cpu")
  assert env.task.name == "cartpole" and env.task.cfg.x_lim == 0.4
  # it declares no suite (catwarp/capabilities.py): --suite says so in one line
  proc = subprocess.run(
    [sys.executable, "-m", "catwarp.cli", "eval", "--checkpoint", str(tmp_path / "c"), "--suite", "--device", "cpu"],
    capture_output=True,
    text=True,
  )
  assert proc.returncode == 2 and proc.stderr.strip().splitlines()[-1].endswith(
    "task cartpole has no evaluation suite (--suite): use catwarp eval without it"
  ), proc.stderr[-1500:]


def test_tasks_declare_what_they_can_do():
  from catwarp.capabilities import Commanded, FixableCommands, HasSuite, TiledTerrain
  from catwarp.tasks import make_task, task_entry

  want = {"g1-flat": {Commanded, HasSuite}, "solo12-flat": {Commanded, HasSuite},
          "g1-rough": {Commanded, HasSuite, TiledTerrain}, "g1-box": set(), "cartpole": set()}  # fmt: skip
  for name, caps in want.items():
    task = make_task(name)
    assert {c for c in (Commanded, HasSuite, TiledTerrain) if isinstance(task, c)} == caps, name
    assert isinstance(task_entry(name).config(), FixableCommands) == (Commanded in caps), name


def test_a_version_1_checkpoint_still_evaluates(trained, tmp_path):
  """Version 1 stored every task's sections; the task's own are taken, the others ignored."""
  from catwarp.evaluate import env_and_policy_from_checkpoint

  ckpt = torch.load(trained / "model.pt", weights_only=False)
  ckpt["version"] = 1
  ckpt["config"]["cartpole"] = {"x_lim": 0.5, "target_speed": 1.0}
  ckpt["config"]["velocity"]["h_min"] = 0.55
  torch.save(ckpt, tmp_path / "model.pt")
  env, _ = env_and_policy_from_checkpoint(str(tmp_path / "model.pt"), nworld=1, device="cpu")
  assert env.task.name == "g1-flat" and env.task.cfg.h_min == 0.55


def test_checkpoint_of_another_task_is_refused(trained, capsys):
  code = main(["train", "cartpole", *TINY, "--run.max-iterations", "1", "--run.resume", str(trained)])
  assert code == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and "catwarp train cartpole does not fit the resumed run, a g1-flat run" in err[0]


def test_missing_checkpoint_and_invalid_options_give_one_line_errors(tmp_path, capsys):
  assert main(["eval", "--checkpoint", str(tmp_path / "nope.pt")]) == 2
  assert "does not exist" in capsys.readouterr().err
  assert main(["train", "g1-flat", *TINY, "--env.nworld", "0"]) == 2
  assert capsys.readouterr().err.strip() == "catwarp: error: --env.nworld must be >= 1, got 0"
  bad = tmp_path / "bad.pt"
  bad.write_text("not a checkpoint")
  assert main(["eval", "--checkpoint", str(bad)]) == 2
  assert "cannot be read" in capsys.readouterr().err


@pytest.mark.slow
def test_unknown_option_exits_non_zero():
  proc = subprocess.run(
    [sys.executable, "-m", "catwarp.cli", "train", "g1-flat", "--no-such-option", "1"], capture_output=True, text=True
  )
  assert proc.returncode == 2
  assert proc.stderr.strip() == (
    "catwarp: error: unrecognized options: --no-such-option, 1 (catwarp train g1-flat --help lists them)"
  )


def test_missing_robot_package_is_a_one_line_error(monkeypatch, capsys, tmp_path):
  from catwarp.robots import g1
  from catwarp.robots import urdf as urdf_io

  def missing():
    raise urdf_io.RobotPackageError("example-robot-data is not installed")

  monkeypatch.setattr(urdf_io, "robots_root", missing)
  g1.build_model.cache_clear()
  try:
    assert main(["train", "g1-flat", *TINY, "--run.log-dir", str(tmp_path)]) == 2
  finally:
    g1.build_model.cache_clear()
  assert capsys.readouterr().err.strip() == "catwarp: error: example-robot-data is not installed"


def test_buffer_overflow_stops_training_with_a_clear_error(tmp_path, capsys):
  # one constraint row per world cannot hold the feet's contacts: every step overflows
  code = main(
    ["train", "g1-flat", *TINY, "--env.njmax", "1", "--run.max-iterations", "2", "--run.log-dir", str(tmp_path)]
  )
  assert code == 2
  err = capsys.readouterr().err.strip()
  assert err.startswith("catwarp: error: contact/constraint buffers overflowed") and "--env.njmax" in err


def test_the_command_skips_finalisation_but_not_what_an_exit_owes(tmp_path):
  """catwarp.cli.entry (the `catwarp` command): the exit code of main(), non-daemon threads joined
  and atexit handlers run before the process ends without the interpreter's finalisation; with
  CATWARP_CLEAN_EXIT=1 the normal exit, the same outcome."""
  script = tmp_path / "probe.py"
  script.write_text(
    "import atexit, pathlib, sys, threading, time\n"
    "out = pathlib.Path(sys.argv[1])\n"
    "atexit.register(lambda: (out / 'atexit').write_text('ran'))\n"
    "threading.Thread(target=lambda: (time.sleep(0.5), (out / 'thread').write_text('done'))).start()\n"
    "print('buffered, not yet flushed', end='')\n"
    "sys.argv = ['catwarp', *sys.argv[2:]]\n"
    "from catwarp.cli import entry\n"
    "entry()\n"
  )
  for clean in ("0", "1"):
    for args, code in ((["runs", "--help"], 0), (["train", "no-such-task"], 2)):
      out = tmp_path / f"{clean}_{code}"
      out.mkdir()
      proc = subprocess.run([sys.executable, str(script), str(out), *args], capture_output=True, text=True,
                            env={**os.environ, "CATWARP_CLEAN_EXIT": clean}, timeout=120)  # fmt: skip
      assert proc.returncode == code, proc.stderr[-1000:]
      assert (out / "atexit").read_text() == "ran" and (out / "thread").read_text() == "done"
      assert proc.stdout.startswith("buffered, not yet flushed")
  # a training through the command leaves every file whole: the checkpoint, its state, the event file
  proc = subprocess.run([sys.executable, "-m", "catwarp.cli", "train", "cartpole", *TINY, "--run.max-iterations", "2",
                         "--run.log-dir", str(tmp_path), "--run.run-name", "t"], capture_output=True, text=True)  # fmt: skip
  assert proc.returncode == 0, proc.stderr[-1000:]
  run = tmp_path / "t"
  assert torch.load(run / "model.pt", weights_only=False)["iteration"] == 2
  assert (run / "state.pt").stat().st_size > 0 and json.loads((run / "run.json").read_text())
  events = list(run.glob("events.out.tfevents.*"))
  assert len(events) == 1 and events[0].stat().st_size > 1000
