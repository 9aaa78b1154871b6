"""`catwarp bench throughput` end to end on the CPU with tiny worlds: valid JSON and a PNG (no timing checks)."""

import json
import math
import os
import pathlib
import subprocess
import sys
import tarfile
import tempfile
import time

import numpy as np
import pytest

from catwarp.cli import main
from catwarp.robots.g1 import ARM_LINKS
from tests.helpers import WALKING_G1, bench_module


@pytest.mark.slow
def test_throughput_bench_writes_json_and_png(tmp_path):
  out = tmp_path / "tp.json"
  args = ["--nworld", "2", "3", "--steps", "3", "--iterations", "1", "--device", "cpu",
          "--ppo.horizon", "4", "--ppo.minibatch-size", "8", "--out", str(out)]  # fmt: skip
  assert main(["bench", "throughput", *args]) == 0
  payload = json.loads(out.read_text())
  assert payload["device"] == "cpu" and payload["task"] == "g1-flat"
  assert set(payload["versions"]) == {"warp", "mujoco", "mujoco_warp", "torch"}
  assert [r["nworld"] for r in payload["results"]] == [2, 3]
  assert payload["complete"] and not (tmp_path / ".tp.json.tmp").exists()
  for row in payload["results"]:
    for stage in ("physics", "physics_random_actions", "env", "env_random_actions", "rollout", "training"):
      assert row[stage] > 0
    assert row["training_vs_physics_random"] == row["training"] / row["physics_random_actions"]
    assert row["kernels_ms_per_step"] > 0
    assert 0 < row["update_share"] < 1
    split = row["rollout_split_s"]  # policy and storage half-steps timed alone; the env is the rest
    assert split["policy"] > 0 and split["storage"] > 0
    assert split["policy"] + split["storage"] + split["env"] == pytest.approx(
      4 * row["nworld"] / row["rollout"]
    )  # horizon 4
    base = row["baseline_no_cuda_graphs"]  # the eager baseline is timed in the same run
    assert base["training"] > 0 and base["rollout"] > 0 and 0 < base["update_share"] < 1
    assert row["env_vs_physics"] == row["env"] / row["physics"]
    assert 0 <= row["contacts"]["used"] <= row["contacts"]["pool"]
    assert 0 <= row["contacts"]["used_random_actions"] <= row["contacts"]["pool"]
    assert row["contacts"]["pairs"] >= 2 * row["nworld"]  # standing: a foot sphere of each foot, at least
    assert row["contacts"]["pairs_random_actions"] > 0
    assert row["compile_s"] > 0 and row["first_step_s"] > 0
    assert row["kernel_profile"] is None  # Warp's activity timing is CUDA-only
  assert out.with_suffix(".png").stat().st_size > 1000


def test_throughput_times_the_physics_on_a_walking_policys_states(tmp_path):
  ckpt = WALKING_G1
  out = tmp_path / "tp.json"
  args = ["--nworld", "2", "--steps", "3", "--iterations", "1", "--device", "cpu", "--no-baseline", "--checkpoint", str(ckpt),
          "--walking-warmup-steps", "5", "--ppo.horizon", "4", "--ppo.minibatch-size", "8", "--out", str(out)]  # fmt: skip
  assert main(["bench", "throughput", *args]) == 0
  (row,) = json.loads(out.read_text())["results"]
  assert row["physics_walking"] > 0
  assert row["training_vs_physics_walking"] == row["training"] / row["physics_walking"]
  assert main(["bench", "throughput", "--checkpoint", str(tmp_path / "none.pt"), "--device", "cpu"]) == 2


def test_throughput_takes_the_task_options_of_catwarp_train(tmp_path, capsys):
  """--task-options reach the task's config (rough terrain at half the heightfield cell, issue 29's
  roughcost variant); options that catwarp train refuses, or that fail the task's checks, exit 2
  with one line naming --task-options, before any world is built."""
  tp = bench_module("throughput")
  cfg = tp.task_config(tp.Throughput(task="g1-rough", task_options="--terrain.resolution 0.05 --terrain.levels 4"))
  assert cfg.terrain.resolution == 0.05 and cfg.terrain.levels == 4
  assert tp.task_config(tp.Throughput(task="g1-rough")).terrain.resolution == 0.1
  for bad, start in (
    ("--terrain.resolution 0.07", "catwarp: error: --terrain.resolution must divide"),
    ("--terrain.bogus 1", "catwarp: error: --task-options '--terrain.bogus 1': unrecognized options"),
  ):
    assert main(["bench", "throughput", "--task", "g1-rough", f"--task-options={bad}", "--device", "cpu"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(start), line


def test_throughput_takes_the_contact_and_row_pool_of_catwarp_train(tmp_path, capsys):
  """--nconmax / --njmax reach MuJoCo-Warp's pool (roughcost's pool lever), the JSON records them
  with the rows the worlds used at most; values under 1 exit 2 with one line naming the option."""
  out = tmp_path / "tp.json"
  args = ["--nworld", "2", "--steps", "3", "--iterations", "1", "--device", "cpu", "--no-baseline", "--kernel-steps", "0",
          "--nconmax", "24", "--njmax", "96", "--ppo.horizon", "4", "--ppo.minibatch-size", "8", "--out", str(out)]  # fmt: skip
  assert main(["bench", "throughput", *args]) == 0
  payload = json.loads(out.read_text())
  (row,) = payload["results"]
  assert (payload["nconmax"], payload["njmax"]) == (24, 96)
  assert row["contacts"]["pool"] == 24 * 2 and row["contacts"]["rows"] == 96
  # standing on flat ground: at least one foot sphere a foot, 4 pyramidal rows a contact
  assert 8 <= row["contacts"]["rows_max_world"] <= 96 and 8 <= row["contacts"]["rows_max_world_random_actions"] <= 96
  capsys.readouterr()
  assert main(["bench", "throughput", "--njmax", "0", "--device", "cpu"]) == 2
  (line,) = capsys.readouterr().err.strip().splitlines()
  assert "--njmax must be >= 1, got 0" in line, line


def test_joint_limits_splits_each_limits_steps_by_the_feet(tmp_path, capsys):
  """bench/joint_limits.py: classify against hand-made steps, each joint's foot from the kinematic
  tree, and a run of the flat walker: every joint's counts add up, on 2 worlds x 3 steps."""
  jl = bench_module("joint_limits")
  past = np.array([[1, 1, 1, 1, 0], [0, 1, 0, 0, 1]], bool)
  front = np.array([[1, 0, 1, 0, 1], [0, 0, 0, 0, 0]], bool)
  back = np.array([[0, 1, 1, 0, 1], [1, 0, 0, 0, 1]], bool)
  assert jl.classify(past, front, back) == {"hits": 6, "swing": 2, "stance": 4, "front": 1, "back": 2, "both": 1}
  from catwarp.robots.g1 import FEET, build_model

  m = build_model()
  feet = [m.body(b).id for b in FEET]
  assert jl.foot_of(m, m.joint("right_ankle_pitch_joint").id, feet) == 1
  assert jl.foot_of(m, m.joint("left_hip_pitch_joint").id, feet) == 0
  assert jl.foot_of(m, m.joint("waist_yaw_joint").id, feet) is None
  out = tmp_path / "limits.json"
  args = ["--checkpoint", str(WALKING_G1), "--nworld", "2", "--steps", "3", "--device", "cpu",
          "--task-options", "--robot.sole-spheres 3", "--out", str(out)]  # fmt: skip
  assert jl.main(args) == 0
  r = json.loads(out.read_text())
  assert r["world_steps"] == 6 and r["tile"] is None and r["joints"]["left_ankle_pitch_joint"]["foot"] == FEET[0]
  assert r["task_options"] == "--robot.sole-spheres 3" and r["falls"] == 0  # the walker stands its 3 steps
  for joint in r["joints"].values():
    assert joint["q_min"] <= joint["q_max"]
    for counts in (joint["past_lower"], joint["past_upper"], joint["over_torque"]):
      assert counts["hits"] == counts["swing"] + counts["stance"] <= 6
      assert counts["stance"] == counts["front"] + counts["back"] + counts["both"]
  with pytest.raises(SystemExit) as e:
    jl.main([*args[:-1], str(tmp_path / "x.json"), "--tile", "stairs_up:5"])
  assert e.value.code == 2 and "--tile: the checkpoint's task g1-flat has no terrain grid" in capsys.readouterr().err


@pytest.mark.slow
def test_throughput_builds_the_task_with_its_own_robot_section(tmp_path):
  """The bench times the task as catwarp train builds it: g1-rough's G1 with 8 Newton iterations and
  no arm colliders (pool 32 a world), not a G1 with the robot defaults (5 iterations, the arms: what
  every g1-rough bench ran before 2026-12-24 22:00); --task-options changes it as train's options do."""
  small = "--terrain.levels 2 --terrain.kinds flat stairs_up"
  args = ["--task", "g1-rough", "--nworld", "2", "--steps", "2", "--iterations", "1", "--device", "cpu",
          "--no-baseline", "--kernel-steps", "0", "--ppo.horizon", "4", "--ppo.minibatch-size", "8"]  # fmt: skip
  for options, iterations, arms, pool in (
    ("", 8, False, 32),
    (" --robot.iterations 6 --robot.arm-contacts", 6, True, 48),
  ):
    out = tmp_path / f"tp{iterations}.json"
    assert main(["bench", "throughput", *args, f"--task-options={small}{options}", "--out", str(out)]) == 0
    payload = json.loads(out.read_text())
    assert (payload["robot"]["iterations"], payload["robot"]["arm_contacts"]) == (iterations, arms)
    assert payload["results"][0]["contacts"]["pool"] == pool * 2


def test_contact_pool_reads_the_rows_and_contacts_worlds_use(tmp_path, capsys):
  """bench/contact_pool.py: the flat walker's actor on g1-rough, then N(0, 0.8) actions; every
  world's constraint rows are 4 a contact (pyramidal cones) plus limits, within the task's pool.
  With a pool too small (8 rows a world) the overflowing world-steps are counted, and the rows read
  are those asked for; a bad drive or size exits 2 naming the option."""
  cp = bench_module("contact_pool")
  out = tmp_path / "pool.json"
  args = ["--task", "g1-rough", "--checkpoint", str(WALKING_G1), "--nworld", "3", "--steps", "4", "--device", "cpu",
          "--drives", "policy", "normal_0.8", "--out", str(out)]  # fmt: skip
  assert cp.main(args) == 0
  payload = json.loads(out.read_text())
  assert payload["task"] == "g1-rough" and (payload["nconmax"], payload["njmax"]) == (32, 128)
  assert set(payload["drives"]) == {"policy", "normal_0.8"}
  for r in payload["drives"].values():
    assert 4 <= r["rows_max"] <= 128 and 1 <= r["contacts_max_world"] <= r["pool_max"] <= 32 * 3
    assert 4 * r["contacts_max_world"] <= r["rows_max"]  # no world's rows are fewer than its contacts' 4 each
    assert r["rows_median_world"] <= r["rows_p99_world"] <= r["rows_max"] and r["overflow_world_steps"] == 0
    assert r["world_steps"] == 3 * 4 and 0 <= r["solver_limit_world_steps"] <= 12 and 0 <= r["falls"] <= 12
    assert all(0 < share <= 1 for share in r["touching"].values()) and "world" not in r["touching"]
    assert not [body for body in r["touching"] if body.endswith(ARM_LINKS)]  # g1-rough's G1 has no arm colliders
  feet = [payload["drives"]["policy"]["touching"].get(f"{side}_ankle_roll_link", 0.0) for side in ("left", "right")]
  assert min(feet) > 0 and sum(feet) >= 1  # a walker: a foot on the ground at every step, both in turn
  small = tmp_path / "small.json"
  args = ["--task", "g1-rough", "--nworld", "3", "--steps", "4", "--device", "cpu", "--njmax", "8",
          "--drives", "normal_0.8", "--out", str(small)]  # fmt: skip
  assert cp.main(args) == 0
  (r,) = json.loads(small.read_text())["drives"].values()
  assert r["rows_max"] > 8 and r["overflow_world_steps"] > 0  # nefc counts the rows asked for, past njmax
  # one Newton iteration with a line search of one: the solver stops short in every world-step
  args = ["--task", "g1-rough", "--task-options", "--robot.iterations 1 --robot.ls-iterations 1", "--nworld", "3",
          "--steps", "4", "--device", "cpu", "--drives", "normal_0.8", "--out", str(small)]  # fmt: skip
  assert cp.main(args) == 0
  (r,) = json.loads(small.read_text())["drives"].values()
  assert r["solver_limit_world_steps"] == r["world_steps"] == 12
  for bad, word in ((["--drives", "walk"], "--drives"), (["--njmax", "0"], "--njmax must be >= 1")):
    with pytest.raises(SystemExit) as e:
      cp.main([*bad, "--out", str(tmp_path / "x.json")])
    assert e.value.code == 2 and word in capsys.readouterr().err


def test_recorded_walking_states_come_from_the_policy():
  import torch

  record_states = bench_module("throughput").record_states
  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.tasks import make_task

  env = Env(make_task("g1-flat"), EnvConfig(nworld=2, device="cpu", seed=3))
  states = record_states(env, 3, act=lambda obs: torch.full((2, 12), 0.4), warmup=2)
  key = env.mjm.key_ctrl[0][env.task.actuator_ids(env.mjm)]
  for st in states:  # every recorded step's PD targets are q_0 + 0.25 * 0.4
    torch.testing.assert_close(
      st["ctrl"][:, env.task.actuator_ids(env.mjm)], torch.tensor(key + 0.1, dtype=torch.float32).expand(2, 12)
    )


def test_replayed_physics_steps_the_recorded_states():
  """The random-action physics limit replays the states the env visited: the physics graph launched
  on a recorded state lands on the next recorded state in every world that was not reset."""
  import torch
  import warp as wp

  tp = bench_module("throughput")
  _physics_graph, record_states, time_replay = tp._physics_graph, tp.record_states, tp.time_replay
  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.tasks import make_task

  env = Env(make_task("g1-flat"), EnvConfig(nworld=3, device="cpu", seed=3))
  graph = _physics_graph(env)
  states = record_states(env, 6)
  assert not torch.equal(states[0]["ctrl"], states[1]["ctrl"])  # fresh actions every step
  checked = 0
  for k in range(len(states) - 1):
    assert time_replay(env, graph, [states[k]]) > 0
    qpos, qvel = (wp.to_torch(getattr(env.d, f)) for f in ("qpos", "qvel"))
    kept = states[k]["done"] == 0
    torch.testing.assert_close(qpos[kept], states[k + 1]["qpos"][kept], rtol=0, atol=0)
    torch.testing.assert_close(qvel[kept], states[k + 1]["qvel"][kept], rtol=0, atol=0)
    checked += int(kept.sum())
  assert checked > 0


def test_kernel_times_are_split_into_ours_and_mujoco_warps():
  """The per-kernel profile's bookkeeping, on hand-made timing results (ms) of two env steps."""
  import warp as wp

  import catwarp.kernels.cat  # noqa: F401  (its kernels are among catwarp's)

  tp = bench_module("throughput")
  _catwarp_kernel_names, split_kernel_times = tp._catwarp_kernel_names, tp.split_kernel_times

  ours = _catwarp_kernel_names()
  assert {"batch_max_kernel", "delta_kernel"} <= ours and "solve_kernel" not in ours
  R = type("R", (), {})

  def res(name, filt, ms):
    r = R()
    r.name, r.filter, r.elapsed = name, filt, ms
    return r

  K = wp.TIMING_KERNEL
  results = [
    res("forward kernel delta_kernel_3f2a9c10", K, 0.010), res("forward kernel delta_kernel_3f2a9c10", K, 0.014),
    res("forward kernel solve_kernel_0a1b2c3d", K, 0.300), res("forward kernel solve_kernel_0a1b2c3d", K, 0.340),
    res("forward kernel batch_max_kernel_77aa0012", K, 0.002), res("memset", wp.TIMING_MEMSET, 0.004),
  ]  # fmt: skip
  out = split_kernel_times(results, ours, steps=2)
  assert out["steps"] == 2
  assert out["ms_per_step"] == pytest.approx({"catwarp": 0.013, "mujoco_warp": 0.32, "copies": 0.002})
  by = {k["name"]: k for k in out["kernels"]}
  assert [k["name"] for k in out["kernels"]] == ["solve_kernel", "delta_kernel", "memset", "batch_max_kernel"]
  assert by["delta_kernel"] == {
    "name": "delta_kernel",
    "group": "catwarp",
    "launches_per_step": 1.0,
    "ms_per_step": pytest.approx(0.012),
  }
  assert by["solve_kernel"]["group"] == "mujoco_warp" and by["memset"]["group"] == "copies"
  fill = split_kernel_times([res("builtin kernel wp::fill", wp.TIMING_KERNEL_BUILTIN, 0.006)], ours, steps=3)
  assert fill["ms_per_step"] == pytest.approx({"catwarp": 0.0, "mujoco_warp": 0.0, "copies": 0.002})
  assert fill["kernels"][0]["name"] == "builtin kernel wp::fill"


@pytest.mark.slow
def test_bench_script_and_bad_options(tmp_path):
  proc = subprocess.run(
    [
      sys.executable,
      str(pathlib.Path(__file__).parents[1] / "bench/throughput.py"),
      "--nworld",
      "0",
      "--device",
      "cpu",
    ],
    capture_output=True,
    text=True,
  )
  assert proc.returncode == 2
  assert proc.stderr.strip().endswith("bench: --nworld needs values >= 1, got (0,)")


def test_train_eval_refuses_a_half_given_grid_before_training(tmp_path):
  script = pathlib.Path(__file__).parents[1] / "bench/train_eval.py"
  proc = subprocess.run([sys.executable, str(script), "--grid-lo", "0", "0", "0", "--device", "cpu",
                         "--out", str(tmp_path)], capture_output=True, text=True)  # fmt: skip
  assert proc.returncode == 2 and proc.stderr.strip().splitlines()[-1].endswith(
    "error: --grid-lo needs --grid-hi too, got ((0.0, 0.0, 0.0), None)"
  )
  assert not (tmp_path / "run").exists()
  # a task whose suite has no command grid is refused before training too
  grid = ["--grid-lo", "0", "0", "0", "--grid-hi", "1", "0", "0"]
  proc = subprocess.run([sys.executable, str(script), "--task", "g1-rough", *grid, "--device", "cpu",
                         "--out", str(tmp_path)], capture_output=True, text=True)  # fmt: skip
  assert proc.returncode == 2 and proc.stderr.strip().splitlines()[-1].endswith(
    "error: --grid-lo: the terrain suite has no command grid (its tiles are walked at 0.6 m/s)"
  )
  assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_train_eval_script_writes_summary_and_curve(tmp_path):
  script = pathlib.Path(__file__).parents[1] / "bench/train_eval.py"
  args = ["--nworld", "4", "--max-time-s", "3", "--trials", "2", "--suite-trials", "1", "--suite-duration-s", "1",
          "--device", "cpu", "--out", str(tmp_path), "--ppo.horizon", "4", "--ppo.minibatch-size", "8", "--ppo.epochs", "1",
          "--run.no-console", "--sample-memory-s", "0.5"]  # fmt: skip
  proc = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True)
  assert proc.returncode == 0, proc.stderr[-2000:]
  summary = json.loads((tmp_path / "summary.json").read_text())
  # the training doubles as a soak: memory sampled while it ran, throughput per minute, the verdicts
  soak = summary["soak"]
  assert len(soak["samples"]) >= 4 and min(s["rss_mib"] for s in soak["samples"]) > 50
  # on the training's clock: the first sample is taken during start-up, before training began
  assert soak["samples"][0]["t_s"] < 0 < soak["samples"][-1]["t_s"] <= summary["training_wall_s"] + 1.0
  assert all(x["process_t_s"] >= 0 for x in soak["samples"])
  assert soak["throughput_per_minute"][0]["iterations"] == summary["iterations"]
  assert set(soak["verdicts"]) >= {"gpu_flat", "rss_flat", "throughput_steady"}
  assert (tmp_path / "soak.png").stat().st_size > 1000
  assert summary["device"] == "cpu" and summary["nworld"] == 4 and summary["iterations"] > 2
  assert summary["protocol"]["trials"] == 2 and summary["protocol"]["name"] == "paper protocol"
  assert set(summary["passed"]) >= {"track_lin", "falls", "train_time", "suite_walks"}
  # the budget counts training only: the two warm-up iterations (compilation) are kept apart
  assert summary["training_wall_s"] >= 3.0 and summary["warmup_s"] > 0
  assert summary["startup_s"] > summary["warmup_s"]
  stages = summary["startup_stages_s"]
  assert set(stages) == {"imports_s", "env_s", "runner_s"} and stages["env_s"] > 0
  assert stages["imports_s"] > 0.3  # torch, warp and mujoco: counted from catwarp's first import
  assert summary["startup_s"] > summary["warmup_s"] + sum(stages.values())
  runner = summary["runner_stages_s"]  # runner_s split, within it
  assert set(runner) == {"policy_s", "ppo_s", "resume_s", "collector_s"} and min(runner.values()) >= 0
  assert sum(runner.values()) <= stages["runner_s"] and runner["policy_s"] > 0
  ppo = summary["ppo_stages_s"]  # ppo_s split: the first device tensor, Adam, the compile wrappers
  assert set(ppo) == {"device_s", "adam_s", "compile_s"} and 0 < sum(ppo.values()) <= runner["ppo_s"]
  assert summary["bookkeeping_s"] > 0  # logging and checkpoints between iterations: apart from both
  parts = summary["training_wall_s"] + summary["bookkeeping_s"] + summary["startup_s"]
  assert parts == pytest.approx(summary["process_wall_s"])
  assert summary["stability"]["approx_kl_median"] >= 0
  assert summary["init_actor"] is None  # a run from scratch
  assert (tmp_path / "curve.png").stat().st_size > 1000 and (tmp_path / "model.pt").is_file()


def test_train_eval_no_eval_trains_and_leaves_the_evaluation_to_later(tmp_path):
  """--no-eval: the training's figures, curve and checkpoint, no suite and no verdict on the policy."""
  script = pathlib.Path(__file__).parents[1] / "bench/train_eval.py"
  args = ["--nworld", "4", "--max-time-s", "1", "--device", "cpu", "--out", str(tmp_path), "--no-eval",
          "--ppo.horizon", "4", "--ppo.minibatch-size", "8", "--ppo.epochs", "1", "--run.no-console"]  # fmt: skip
  proc = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True)
  assert proc.returncode == 0, proc.stderr[-2000:]
  summary = json.loads((tmp_path / "summary.json").read_text())
  assert summary["evaluated"] is False and summary["passed"] == {"train_time": True}
  assert "suite" not in summary and "protocol" not in summary and summary["iterations"] > 2
  assert summary["training_wall_s"] >= 1.0 and summary["device"] == "cpu"
  assert (tmp_path / "curve.png").stat().st_size > 1000 and (tmp_path / "model.pt").is_file()
  assert "evaluate" in proc.stdout and str(tmp_path / "model.pt") in proc.stdout


def test_stability_finds_the_largest_drop_after_reaching_the_threshold():
  te = bench_module("train_eval")
  track = [0.2, 0.5, 0.72, 0.8, 0.75, 0.6, 0.78, 0.79]  # peak 0.8 then 0.6: a drop of 0.2
  hist = [{"track_lin": x, "elapsed_s": float(i), "approx_kl": 0.01 * i, "clipfrac": 0.1} for i, x in enumerate(track)]
  s = te.stability(hist)
  assert s["first_reached_s"] == 2.0 and s["max_drop_after_reached"] == pytest.approx(0.2) and s["collapsed"]
  assert s["approx_kl_median"] == pytest.approx(0.055) and s["approx_kl_max"] == pytest.approx(0.07)
  assert te.stability(hist[:2])["max_drop_after_reached"] is None  # never reached 0.7


def test_a_resumed_checkpoint_past_its_budget_is_evaluated_not_trained(tmp_path):
  import torch

  te = bench_module("train_eval")
  (tmp_path / "run").mkdir()
  ckpt = tmp_path / "run" / "model.pt"
  torch.save({"iteration": 2000, "elapsed_s": 601.0}, ckpt)
  assert te.finished_resume(["--run.resume", str(ckpt)], 600.0, 100000) == ckpt
  assert te.finished_resume(["--x", "1", "--run.resume", str(tmp_path / "run")], 600.0, 100000) == ckpt  # its folder
  assert te.finished_resume(["--run.resume", str(ckpt)], 900.0, 100000) is None  # time left: trained on
  assert te.finished_resume(["--run.resume", str(ckpt)], 900.0, 2000) == ckpt  # at its iteration limit
  assert te.finished_resume(["--run.resume", str(tmp_path / "none.pt")], 600.0, 100000) is None
  assert te.finished_resume(["--ppo.epochs", "2"], 600.0, 100000) is None


def test_a_resumed_run_reports_this_process_start_up_and_soak(tmp_path):
  """A run resumed at 600 s of training (a lease taken back) and trained to 780 s here: the start-up
  is this process's wall less the 180 s it trained and the 3 s of bookkeeping it did (not a negative
  figure from the whole run's 780 s), and the soak judges this process's samples and minutes only,
  on its own training clock (the H100-then-H200 run of 2026-12-21 read 4832 MiB of growth from the
  sample taken before its env existed)."""
  import types

  import torch

  te = bench_module("train_eval")

  def row(t, sps):
    return {"elapsed_s": t, "env_steps_per_s": sps, "update_s": 0.1, "collect_s": 0.9, "track_lin": 0.5,
            "approx_kl": 0.01, "clipfrac": 0.1}  # fmt: skip

  history = [row(float(t), 300.0) for t in range(0, 600, 10)] + [row(float(t), 100.0) for t in range(600, 781, 10)]
  (tmp_path / "run").mkdir()
  before, after = tmp_path / "before.pt", tmp_path / "run" / "model.pt"
  torch.save({"iteration": 60, "elapsed_s": 600.0, "bookkeeping_s": 10.0, "warmup_s": 40.0}, before)
  cfg = {"env": {"nworld": 4}, "ppo": {"horizon": 24}}
  last = {
    "iteration": 79,
    "elapsed_s": 780.0,
    "bookkeeping_s": 13.0,
    "warmup_s": 49.0,
    "history": history,
    "config": cfg,
  }
  torch.save(last, after)
  resumed = te.resume_point(["--run.resume", str(before)])
  assert resumed == {"iteration": 60, "elapsed_s": 600.0, "bookkeeping_s": 10.0, "warmup_s": 40.0}
  assert te.resume_point(["--ppo.epochs", "2"]) is None
  figures, _ = te.summarize_run(tmp_path / "run", 200.0, resumed)
  assert figures["startup_s"] == pytest.approx(200.0 - 180.0 - 3.0) and figures["resumed_at"] == resumed
  assert figures["warmup_s"] == pytest.approx(9.0)  # this process's warm-up, not both processes'
  whole = te.summarize_run(tmp_path / "run", 800.0)[0]  # read as a run from scratch
  assert whole["startup_s"] == pytest.approx(800.0 - 780.0 - 13.0) and whole["warmup_s"] == 49.0
  # this process: 20 s of start-up (the env not built yet: no device memory), then 180 s of training
  samples = [{"t_s": 0.0, "rss_mib": 600.0, "gpu_mib": 0.0}] + [
    {"t_s": 20.0 + t, "rss_mib": 2200.0, "gpu_mib": 4832.0} for t in (0.0, 60.0, 120.0, 180.0)
  ]
  sampler = types.SimpleNamespace(samples=samples, ended_s=200.0)
  soak = te.soak_figures(sampler, history, 780.0, "g1-rough", 4, tmp_path, resumed)
  assert [x["t_s"] for x in soak["samples"]] == pytest.approx([-20.0, 0.0, 60.0, 120.0, 180.0])
  assert [m["minute"] for m in soak["throughput_per_minute"]] == [0, 1, 2, 3]
  assert all(m["env_steps_per_s"] == 100.0 for m in soak["throughput_per_minute"])  # none of the first process's
  v = soak["verdicts"]
  assert v["gpu_growth_mib"] == 0.0 and v["gpu_flat"] and v["rss_flat"] and v["throughput_steady"]
  assert soak["resumed_at_s"] == 600.0 and (tmp_path / "soak.png").stat().st_size > 1000


def test_fault_figures_count_overflow_nonfinite_worlds_and_the_solver_limit():
  te = bench_module("train_eval")
  hist = [
    {"overflow_rate": 0.0, "nonfinite_worlds": 0.0, "solver_limit_rate": 0.001},
    {"overflow_rate": 2e-5, "nonfinite_worlds": 3.0, "solver_limit_rate": 0.003},
    {"overflow_rate": 0.0, "nonfinite_worlds": 1.0, "solver_limit_rate": 0.002},
  ]
  f = te.fault_figures(hist)
  assert f["overflow_iterations"] == 1 and f["overflow_rate_max"] == pytest.approx(2e-5)
  assert f["nonfinite_worlds"] == 4
  assert f["solver_limit_rate_mean"] == pytest.approx(0.002) and f["solver_limit_rate_max"] == pytest.approx(0.003)
  assert te.fault_figures([{"reward": 1.0}]) == dict.fromkeys(f)  # an older history: nothing to count


def test_curriculum_figures_per_minute_rising_and_each_kinds_last_level():
  te = bench_module("train_eval")
  # minute 0 demotes (1.2 -> 0.6), then the mean level rises every minute; stairs lag behind flat
  level = {0: [1.2, 0.6], 1: [1.0, 1.4], 2: [2.0, 2.2], 3: [3.0]}
  hist = [
    {
      "elapsed_s": 60.0 * m + 20.0 * i,
      "terrain_level": x,
      "terrain_level_flat": x + 1.0,
      "terrain_level_stairs": x - 0.5,
    }
    for m, xs in level.items()
    for i, x in enumerate(xs)
  ]
  c = te.curriculum_figures(hist)
  rows = c["per_minute"]
  assert [r["minute"] for r in rows] == [0, 1, 2, 3] and [r["iterations"] for r in rows] == [2, 2, 2, 1]
  assert [r["terrain_level"] for r in rows] == pytest.approx([0.9, 1.2, 2.1, 3.0])
  assert c["per_minute"][2]["terrain_level_stairs"] == pytest.approx(1.6)
  assert c["rising"] and c["largest_fall"] == 0.0
  assert list(c["final_by_kind"]) == ["stairs", "flat"] and c["final_by_kind"]["stairs"] == pytest.approx(2.5)
  hist[-1]["terrain_level"] = 1.9  # minute 3 below minute 2 (2.1)
  c = te.curriculum_figures(hist)
  assert not c["rising"] and c["largest_fall"] == pytest.approx(0.2)
  assert not te.curriculum_figures(hist[:1] + hist[:1])["rising"]  # one minute: nothing to rise over
  assert te.curriculum_figures([{"elapsed_s": 1.0, "track_lin": 0.5}]) is None  # flat ground
  assert c["ceiling"] is None and c["state_by_kind"] == {"stairs": "rising", "flat": "rising"}  # no level shares
  assert "level_shares" not in c["per_minute"][0]


def test_the_curriculum_ceiling_is_the_mean_of_a_kind_that_always_promotes():
  """From the last level a promoted world goes to a random one: the chain of always-promoting
  worlds settles at 2 (levels - 1) / 3, which curriculum_figures calls the ceiling; a kind at 0.85
  of it or above is solved, below it one that gained less than 0.05 in the last minute is stalled."""
  te = bench_module("train_eval")
  rng = np.random.default_rng(0)
  for levels in (3, 10):
    level, seen = np.zeros(20000, int), []
    for _ in range(200):
      level = level + 1
      top = level >= levels
      level[top] = rng.integers(0, levels, top.sum())
      seen.append(level.mean())
    assert np.mean(seen[100:]) == pytest.approx(te.curriculum_ceiling(levels), abs=0.02)
  shares = {f"terrain_share_L{k}": 0.1 for k in range(10)}
  per_minute = {"flat": [2.0, 5.0, 5.2], "stairs": [1.0, 2.0, 2.5], "blocks": [1.0, 4.0, 4.02]}
  hist = [
    {
      "elapsed_s": 60.0 * m + 1.0,
      "terrain_level": 3.0,
      **shares,
      **{f"terrain_level_{k}": v[m] for k, v in per_minute.items()},
    }
    for m in range(3)
  ]
  hist[0] = {**hist[0], "terrain_share_L0": 0.5, "terrain_share_L9": 0.0}  # minute 0: half the worlds on L0, none on L9
  c = te.curriculum_figures(hist)
  assert c["per_minute"][0]["level_shares"] == pytest.approx([0.5] + [0.1] * 8 + [0.0])
  assert c["per_minute"][1]["level_shares"] == pytest.approx([0.1] * 10)
  assert c["ceiling"] == pytest.approx(6.0)
  assert c["state_by_kind"] == {"stairs": "rising", "blocks": "stalled", "flat": "ceiling"}  # 5.2 >= 0.85 x 6.0
  assert c["stalled"] == ["blocks"]


def test_curve_draws_the_terrain_levels_when_the_history_has_them(tmp_path):
  te = bench_module("train_eval")
  row = {
    "track_lin": 0.5,
    "reward": 1.0,
    "delta": 0.01,
    "fall_rate": 0.001,
    "violation/torque": 0.01,
    "approx_kl": 0.01,
  }
  flat = [{**row, "elapsed_s": 60.0 * i} for i in range(3)]
  rough = [
    {**r, "terrain_level": 1.0 + i, "terrain_share_L0": 0.5, "terrain_share_L1": 0.5, "terrain_level_flat": 2.0 + i,
     "terrain_level_stairs_up": 0.5 * i} for i, r in enumerate(flat)
  ]  # fmt: skip
  te.plot_curve(flat, tmp_path / "flat.png")
  te.plot_curve(rough, tmp_path / "rough.png")
  from PIL import Image

  # a fifth panel for the levels: the same height, a wider figure
  (wf, hf), (wr, hr) = Image.open(tmp_path / "flat.png").size, Image.open(tmp_path / "rough.png").size
  assert hf == hr and wr > wf * 1.2


@pytest.mark.slow
def test_time_to_walk_measures_resumes_and_stops_at_the_first_budget_that_walks(tmp_path, monkeypatch):
  ttw = bench_module("time_to_walk")
  calls = []

  def fake_measure(args, train_args, seed, budget, runs):  # a seed walks from 60 s of training
    calls.append((seed, budget))
    walks = budget >= 60
    return {"seed": seed, "budget_s": budget, "walks": walks, "targets_met": 4 if walks else 2,
            "training_wall_s": budget, "warmup_s": 1.0, "startup_s": 5.0, "env_steps_per_s_mean": 1.0,
            "stability": {"max_drop_after_reached": None, "approx_kl_median": 0.01},
            "cases": [{"name": c.name, "v_xy_error": 0.02, "yaw_rate_error": 0.3 / budget} for c in ttw.suite.GRID],
            "curve": {k: [0.0, 1.0] for k in ttw.CURVE_KEYS}}  # fmt: skip

  monkeypatch.setattr(ttw, "measure", fake_measure)
  argv = ["--seeds", "0", "1", "--budgets", "120", "30", "60", "--out", str(tmp_path), "--device", "cpu"]
  assert ttw.main(argv) == 0
  assert calls == [(0, 30), (0, 60), (1, 30), (1, 60)]  # smallest first, stops at the first that walks
  table = json.loads((tmp_path / "time_to_walk.json").read_text())
  assert table["seeds"] == [
    {"seed": 0, "smallest_budget_s": 60, "measured_budgets_s": [30, 60]},
    {"seed": 1, "smallest_budget_s": 60, "measured_budgets_s": [30, 60]},
  ]
  assert (tmp_path / "time_to_walk.png").stat().st_size > 1000 and (tmp_path / "curves.png").is_file()
  calls.clear()  # a second call resumes: only the new seed is measured
  assert ttw.main(argv[:3] + ["2"] + argv[3:]) == 0
  assert calls == [(2, 30), (2, 60)]
  calls.clear()  # a call for one seed keeps the other seeds' summaries
  assert ttw.main(["--seeds", "1", "--budgets", "240", "--all-budgets", "--out", str(tmp_path), "--device", "cpu"]) == 0
  assert calls == [(1, 240)]
  table = json.loads((tmp_path / "time_to_walk.json").read_text())
  assert [s["seed"] for s in table["seeds"]] == [0, 1, 2] and table["seeds"][1]["measured_budgets_s"] == [30, 60, 240]
  with pytest.raises(SystemExit, match="other settings"):  # a table of other settings is not mixed in
    ttw.main(argv + ["--ppo.lr", "1e-3"])
  table["device"] = "another card"  # nor one measured on another device
  (tmp_path / "time_to_walk.json").write_text(json.dumps(table))
  with pytest.raises(SystemExit, match="another device"):
    ttw.main(argv)
  (tmp_path / "time_to_walk.png").unlink()  # but any machine may redraw its figures
  assert ttw.main(["--plot-only", "--out", str(tmp_path)]) == 0 and (tmp_path / "time_to_walk.png").is_file()
  assert ttw.worst_grid_errors(table["rows"]["seed1_budget240"]) == (0.02, 0.3 / 240)


def _run_script(name: str, args: list[str], out: pathlib.Path) -> dict:
  """bench/NAME.py run as a user runs it, with --out OUT; returns its OUT/NAME.json."""
  script = pathlib.Path(__file__).parents[1] / "bench" / f"{name}.py"
  proc = subprocess.run([sys.executable, str(script), *args, "--out", str(out)], capture_output=True, text=True)
  assert proc.returncode == 0, proc.stderr[-2000:]
  return json.loads((out / f"{name}.json").read_text())


STAND_IN_MJLAB = """
import json, pathlib, sys
a = sys.argv[1:]
n = [int(x) for x in a[a.index("--nworld") + 1 : a.index("--iterations")]]
pathlib.Path(a[a.index("--out") + 1]).write_text(json.dumps({"peer": "mjlab", "device": "cpu", "date": "d", "results": [
  {"nworld": k, "training": 50.0, "update_share": 0.3, "sim": {"iterations": 7, "ls_iterations": 9}} for k in n]}))
"""


@pytest.mark.slow
def test_peer_compare_runs_both_sides_and_writes_ratios(tmp_path):
  """The side-by-side driver with a stand-in for mjlab's script (mjlab itself is never installed here)."""
  fake = tmp_path / "fake_mjlab.py"
  fake.write_text(STAND_IN_MJLAB)
  out = tmp_path / "peer.json"
  script = pathlib.Path(__file__).parents[1] / "bench/peers/compare.py"
  args = ["--nworld", "2", "--device", "cpu", "--mjlab-script", str(fake), "--iterations", "1", "--out", str(out),
          "--catwarp-args=--steps 2 --ppo.horizon 4 --ppo.minibatch-size 8"]  # fmt: skip
  scratch = lambda: set(pathlib.Path(tempfile.gettempdir()).glob("catwarp-peer-*"))  # noqa: E731
  before = scratch()
  proc = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True)
  assert proc.returncode == 0, proc.stderr[-2000:]
  assert scratch() <= before  # its scratch folder is gone
  payload = json.loads(out.read_text())
  (row,) = payload["rows"]
  assert row["nworld"] == 2 and row["mjlab_training"] == 50.0
  assert row["ratio"] == row["catwarp_training"] / 50.0 > 0
  assert row["ratio_matched_solver"] == row["catwarp_matched_solver_training"] / 50.0 > 0
  assert payload["catwarp_matched_solver"]["robot"]["iterations"] == 7  # mjlab's solver settings were used
  assert payload["catwarp_matched_solver"]["robot"]["ls_iterations"] == 9
  assert out.with_suffix(".png").stat().st_size > 1000


@pytest.mark.slow
def test_throughput_bench_measures_data_parallel_scaling(tmp_path):
  out = tmp_path / "tp.json"
  args = ["--nworld", "2", "--steps", "2", "--iterations", "1", "--device", "cpu", "--no-baseline", "--gpus", "2",
          "--scaling-nworld", "3", "--ppo.horizon", "4", "--ppo.minibatch-size", "8", "--out", str(out)]  # fmt: skip
  assert main(["bench", "throughput", *args]) == 0
  scaling = json.loads(out.read_text())["scaling"]
  assert [r["gpus"] for r in scaling] == [1, 2] and all(r["nworld_per_gpu"] == 3 for r in scaling)
  assert scaling[0]["efficiency"] == 1.0
  assert scaling[1]["efficiency"] == scaling[1]["training"] / (2 * scaling[0]["training"]) > 0


def test_update_profile_times_each_variant_on_the_cpu(tmp_path):
  """bench/update_profile.py end to end on synthetic rollouts of 4 worlds (no timing checks)."""
  mod = bench_module("update_profile")
  out = tmp_path / "up.json"
  assert (
    mod.main(
      [
        "--nworld",
        "4",
        "--updates",
        "1",
        "--variants",
        "defaults",
        "foreach-adam",
        "--device",
        "cpu",
        "--out",
        str(out),
      ]
    )
    == 0
  )
  payload = json.loads(out.read_text())
  assert payload["device"] == "cpu" and payload["dims"] == [49, 49, 12]
  (row,) = payload["results"]
  assert row["nworld"] == 4 and row["kernels"] is None  # the kernel table is CUDA's
  for v in row["variants"].values():
    # 24 x 4 samples in one minibatch (16384 > 96), 5 epochs: 5 steps; no graph on the CPU
    assert v["update_ms"] > 0 and v["minibatch_steps"] == 5 and not v["graph"]
  with pytest.raises(SystemExit):  # bad input is refused before anything runs
    mod.main(["--nworld", "0", "--device", "cpu", "--out", str(tmp_path / "bad.json")])
  assert not (tmp_path / "bad.json").exists()


@pytest.mark.slow
def test_soak_samples_memory_and_judges_growth_and_throughput(tmp_path):
  soak = bench_module("soak")
  result = _run_script("soak", ["--minutes", "0.05", "--interval-s", "0.5", "--nworld", "4", "--device", "cpu",
                                 "--task", "cartpole", "--ppo.horizon", "8", "--ppo.minibatch-size", "16"], tmp_path)  # fmt: skip
  assert result["exit_code"] == 0 and result["iterations"] >= 1 and result["device"] == "cpu"
  assert len(result["samples"]) >= 2 and max(s["rss_mib"] for s in result["samples"]) > 50  # torch alone is more
  assert all(s["gpu_mib"] is None for s in result["samples"])  # no nvidia-smi row on the CPU
  assert (tmp_path / "soak.png").stat().st_size > 1000
  # the verdicts on hand-made samples: growth after the settling minutes, the slowest minute's ratio
  opts = soak.parse(["--settle-min", "1", "--max-gpu-growth-mib", "64", "--max-rss-growth-mib", "100"])[0]
  samples = [
    {"t_s": t, "rss_mib": r, "gpu_mib": g}
    for t, r, g in [(0, 10, None), (60, 500, 900), (120, 550, 900), (180, 700, 1000)]
  ]
  history = [
    {"elapsed_s": e, "env_steps_per_s": v} for e, v in [(10, 1.0), (70, 100.0), (80, 110.0), (130, 90.0), (190, 80.0)]
  ]
  minutes = soak.per_minute(history)
  assert [m["env_steps_per_s"] for m in minutes] == [1.0, 105.0, 90.0, 80.0]
  v = soak.verdicts(samples, minutes, opts)
  assert v["gpu_growth_mib"] == 100 and v["gpu_flat"] is False and v["rss_growth_mib"] == 200 and v["rss_flat"] is False
  assert v["throughput_min_over_median"] == pytest.approx(80 / 90) and v["throughput_steady"] is True


@pytest.mark.slow
def test_time_to_walk_judges_by_a_given_grid_and_hands_it_to_each_seed(tmp_path):
  """--grid-lo/--grid-hi: the suite's grid of that range (a policy trained wider judged by the G1's
  grid), in the table's header (a table of another grid is not mixed in) and in each --gpus seed's argv."""
  ttw = bench_module("time_to_walk")
  wide = ["--velocity.command-lo", "-0.5", "-0.3", "-0.8", "--velocity.command-hi", "1.0", "0.3", "0.8"]
  grid = ["--grid-lo", "-0.5", "-0.3", "-0.5", "--grid-hi", "1.0", "0.3", "0.5"]
  args, train = ttw.parse(["--seeds", "0", "1", "--budgets", "120", "--out", str(tmp_path), *grid, *wide])
  assert train == wide
  cfg = ttw.suite_config(args)
  assert cfg.grid_range((-0.5, -0.3, -0.8), (1.0, 0.3, 0.8)) == ((-0.5, -0.3, -0.5), (1.0, 0.3, 0.5))
  header = ttw.header_of(args, train)
  assert header["suite"]["grid_lo"] == (-0.5, -0.3, -0.5) and header["suite"]["grid_hi"] == (1.0, 0.3, 0.5)
  jobs = ttw.seed_parts(args, train, tmp_path)
  assert set(jobs) == {"seed0", "seed1"}
  for argv in jobs.values():
    assert " ".join(argv).endswith(
      " ".join(["--grid-lo", "-0.5", "-0.3", "-0.5", "--grid-hi", "1.0", "0.3", "0.5", *wide])
    )
    again, _ = ttw.parse(argv[2:])  # the seed's own process parses the same grid
    assert ttw.suite_config(again).grid_lo == (-0.5, -0.3, -0.5)
  plain, _ = ttw.parse(["--seeds", "0", "--budgets", "120", "--out", str(tmp_path)])
  assert ttw.suite_config(plain).grid_lo is None
  with pytest.raises(SystemExit):
    ttw.parse(["--grid-lo", "0", "0", "0"])  # without --grid-hi


def test_the_levers_phase_screens_the_wide_lever_on_the_g1_grid(tmp_path):
  """bench/gpu_evidence.sh levers: the `wide` variant trains turns up to 0.8 rad/s and is judged by
  the G1's grid (its --grid-lo/-hi reach time_to_walk.py's parser, the rest catwarp train)."""
  import shlex

  root = pathlib.Path(__file__).parents[1]
  run = subprocess.run(["bash", "bench/gpu_evidence.sh", str(tmp_path / "out"), "levers"], cwd=root,
                       capture_output=True, text=True, env=argv_logging_python(tmp_path))  # fmt: skip
  assert run.returncode == 0, run.stderr
  (line,) = (tmp_path / "argv").read_text().splitlines()
  assert line.startswith("bench/levers.py") and "--variant base=" in line
  assert "--variant linvel=--velocity.actor-lin-vel --variant" in line  # the actor's base velocity lever
  wide = line.split("--variant wide=")[1].split(" --variant ")[0].split(" --out ")[0]
  ttw = bench_module("time_to_walk")
  args, train = ttw.parse(["--out", str(tmp_path / "w"), *shlex.split(wide)])
  assert train == ["--velocity.command-lo", "-0.5", "-0.3", "-0.8", "--velocity.command-hi", "1.0", "0.3", "0.8"]
  cases = ttw.suite.grid(*ttw.suite_config(args).grid_range((-0.5, -0.3, -0.8), (1.0, 0.3, 0.8)))
  assert [c.command for c in cases] == [c.command for c in ttw.suite.GRID]


def test_the_ttwrough_phase_trains_the_seeds_with_the_options_given(tmp_path):
  """bench/gpu_evidence.sh ttwrough: RTTW_SEEDS x RTTW_BUDGETS fresh g1-rough runs, their policies
  kept, RTTW_ARGS passed on to catwarp train (time_to_walk.py's unknown options)."""
  import shlex

  root = pathlib.Path(__file__).parents[1]
  env = {**argv_logging_python(tmp_path), "RTTW_SEEDS": "1 2", "RTTW_BUDGETS": "600",
         "RTTW_ARGS": "--style.free-kinds stairs_up stairs_down slope"}  # fmt: skip
  run = subprocess.run(["bash", "bench/gpu_evidence.sh", str(tmp_path / "out"), "ttwrough"], cwd=root,
                       capture_output=True, text=True, env=env)  # fmt: skip
  assert run.returncode == 0, run.stderr
  (line,) = (tmp_path / "argv").read_text().splitlines()
  argv = shlex.split(line)
  assert argv[0] == "bench/time_to_walk.py"
  args, train = bench_module("time_to_walk").parse(argv[1:])
  assert (args.task, args.seeds, args.budgets, args.keep_checkpoints) == ("g1-rough", [1, 2], [600.0], True)
  assert train == ["--style.free-kinds", "stairs_up", "stairs_down", "slope"]


def argv_listing_python(tmp_path: pathlib.Path) -> dict:
  """argv_logging_python's, but one argument a line (a call's arguments keep their spaces)."""
  env = argv_logging_python(tmp_path)
  (tmp_path / "bin" / "python3").write_text('#!/bin/sh\nprintf "%s\\n" "$@" >> "$ARGV_LOG"\n')
  return env


def test_the_roughlevers_phase_screens_each_variant_over_the_common_settings(tmp_path):
  """bench/gpu_evidence.sh roughlevers: bench/levers.py on g1-rough with the policies kept, one
  --variant per RLEVERS entry (";" between them, blanks around them dropped), RLEVER_COMMON added to
  each, RLEVER_SEEDS x RLEVER_BUDGETS."""
  root = pathlib.Path(__file__).parents[1]
  env = {**argv_listing_python(tmp_path), "RLEVERS": "base=; sym01=--ppo.symmetry-coef 0.1 ;",
         "RLEVER_COMMON": "--velocity.actor-lin-vel --curriculum.kind-shares 1 1 1 1 2 2 1", "RLEVER_SEEDS": "0 1"}  # fmt: skip
  run = subprocess.run(["bash", "bench/gpu_evidence.sh", str(tmp_path / "out"), "roughlevers"], cwd=root,
                       capture_output=True, text=True, env=env)  # fmt: skip
  assert run.returncode == 0, run.stderr
  argv = (tmp_path / "argv").read_text().splitlines()
  assert argv[0] == "bench/levers.py"
  args, variants = bench_module("levers").parse(argv[1:])
  assert (args.task, args.keep_checkpoints, args.seeds, args.budgets) == ("g1-rough", True, [0, 1], [600.0])
  common = ["--velocity.actor-lin-vel", "--curriculum.kind-shares", "1", "1", "1", "1", "2", "2", "1"]
  assert variants == {"base": common, "sym01": ["--ppo.symmetry-coef", "0.1", *common]}
  assert args.out == str(tmp_path / "out" / "rough_levers")


def test_the_suite_phase_names_a_levers_screens_policies_by_variant(tmp_path):
  """bench/gpu_evidence.sh suite: a levers screen's OUT/VARIANT/runs/RUN/model.pt is VARIANT_RUN.json,
  so that two variants' seed0_budget600 do not write one file."""
  root = pathlib.Path(__file__).parents[1]
  screen = tmp_path / "rough_levers"
  for variant in ("base", "sym01"):
    (screen / variant / "runs" / "seed0_budget600").mkdir(parents=True)
    (screen / variant / "runs" / "seed0_budget600" / "model.pt").write_text("x")
  (screen / "levers.json").write_text("{}")
  out = tmp_path / "out"
  env = {**argv_listing_python(tmp_path), "SUITE_CKPTS": f"{screen}/*/runs/*/model.pt"}
  run = subprocess.run(
    ["bash", "bench/gpu_evidence.sh", str(out), "suite"], cwd=root, capture_output=True, text=True, env=env
  )
  assert run.returncode == 0, run.stderr
  argv = (tmp_path / "argv").read_text().splitlines()
  outputs = [argv[i + 1] for i, a in enumerate(argv) if a == "--output"]
  assert outputs == [f"{out}/suite/base_seed0_budget600.json", f"{out}/suite/sym01_seed0_budget600.json"]


def test_the_suite_phase_evaluates_each_checkpoint_with_the_options_given(tmp_path):
  """bench/gpu_evidence.sh suite: one `catwarp eval --suite` per checkpoint of SUITE_CKPTS, globs
  expanded when the phase runs, SUITE_ARGS added, each into OUT/suite/NAME.json (a model.pt's
  folder, else the file's stem); a missing checkpoint fails the phase and is named."""
  import shlex

  root = pathlib.Path(__file__).parents[1]
  (tmp_path / "ck").mkdir()
  (tmp_path / "ck" / "rough.pt").write_text("x")
  for seed in (0, 1):
    (tmp_path / "runs" / f"seed{seed}_budget600").mkdir(parents=True)
    (tmp_path / "runs" / f"seed{seed}_budget600" / "model.pt").write_text("x")
  out = tmp_path / "out"
  ckpts = f"{tmp_path}/ck/rough.pt {tmp_path}/runs/*/model.pt"
  env = {**argv_logging_python(tmp_path), "SUITE_CKPTS": ckpts, "SUITE_ARGS": "--suite-config.tile-trials 32"}
  run = subprocess.run(
    ["bash", "bench/gpu_evidence.sh", str(out), "suite"], cwd=root, capture_output=True, text=True, env=env
  )
  assert run.returncode == 0, run.stderr
  calls = [shlex.split(line) for line in (tmp_path / "argv").read_text().splitlines()]
  assert [c[c.index("--output") + 1] for c in calls] == [
    f"{out}/suite/{name}.json" for name in ("rough", "seed0_budget600", "seed1_budget600")
  ]
  assert calls[0][:6] == ["-m", "catwarp.cli", "eval", "--checkpoint", f"{tmp_path}/ck/rough.pt", "--suite"]
  assert all(c[6:8] == ["--suite-config.tile-trials", "32"] for c in calls)
  env["SUITE_CKPTS"] = f"{tmp_path}/ck/none.pt"
  run = subprocess.run(
    ["bash", "bench/gpu_evidence.sh", str(out), "suite"], cwd=root, capture_output=True, text=True, env=env
  )
  assert run.returncode != 0 and "suite rc=1" in (out / "steps.txt").read_text()
  assert f"no checkpoint {tmp_path}/ck/none.pt" in (out / "suite.txt").read_text()


def test_the_startup_phase_runs_catwarp_trains_default_compile_workers(tmp_path):
  """bench/gpu_evidence.sh startup: both cold_start.py runs at --workers 0 (catwarp train's default)
  unless STARTUP_WORKERS gives others."""
  import shlex

  root = pathlib.Path(__file__).parents[1]
  cold = bench_module("cold_start")
  for workers, expected in ((None, [0]), ("0 8", [0, 8])):
    here = tmp_path / str(workers).replace(" ", "_")
    (here / "kcache" / "warp").mkdir(parents=True)
    env = {**argv_logging_python(here), "KCACHE_ROOT": str(here / "kcache")}
    if workers is not None:
      env["STARTUP_WORKERS"] = workers
    run = subprocess.run(["bash", "bench/gpu_evidence.sh", str(here / "out"), "startup"], cwd=root,
                         capture_output=True, text=True, env=env)  # fmt: skip
    assert run.returncode == 0, run.stderr
    lines = (here / "argv").read_text().splitlines()
    assert len(lines) == 2
    for line in lines:
      argv = shlex.split(line)
      assert argv[0] == "bench/cold_start.py"
      args, _ = cold.parse(argv[1:])
      assert args.task == "g1-rough" and args.workers == expected


def test_time_to_walk_tables_a_terrain_task_by_its_own_targets(tmp_path, monkeypatch, capsys):
  """g1-rough's suite has other targets than the flat grid's (medium-level errors and falls, the
  protocol, the kick): its rows count those, and the worst errors are the medium ones (no yaw rate
  in a row measured before the terrain table had it)."""
  ttw = bench_module("time_to_walk")
  medium = 5
  by_kind = {k: {"falls": [0.0] * 10, "v_xy_error": [0.01 * (i + 1)] * 10} for i, k in enumerate(("flat", "slope"))}

  def fake_measure(args, train_args, seed, budget, runs):
    return {"seed": seed, "budget_s": budget, "walks": budget >= 60, "targets_met": 4 if budget >= 60 else 3,
            "targets_total": 4, "training_wall_s": budget, "warmup_s": 1.0, "startup_s": 5.0,
            "env_steps_per_s_mean": 1.0, "stability": {"max_drop_after_reached": None, "approx_kl_median": 0.01},
            "cases": [{"name": "push 0.6 rough", "push": 0.6, "falls_after_push": 0.0}],
            "terrain": {"levels": 10, "medium_level": medium, "by_kind": by_kind,
                        "paper_kinds": {"kinds": ["flat"], "passed": {"walks": budget >= 30}}},
            "curve": {k: [0.0, 1.0] for k in ttw.CURVE_KEYS}}  # fmt: skip

  monkeypatch.setattr(ttw, "measure", fake_measure)
  argv = ["--task", "g1-rough", "--seeds", "0", "--budgets", "30", "60", "--out", str(tmp_path), "--device", "cpu"]
  assert ttw.main(argv) == 0
  table = json.loads((tmp_path / "time_to_walk.json").read_text())
  assert table["seeds"][0]["smallest_budget_s"] == 60
  out = capsys.readouterr().out  # each row's line also gives the verdict on the paper's kinds
  assert "budget 30 s: walks=False (on the paper's kinds: walks=True) targets 3/4" in out
  assert ttw.worst_grid_errors(table["rows"]["seed0_budget30"]) == (pytest.approx(0.02), None)
  row = table["rows"]["seed0_budget30"]  # a table with the yaw-rate errors: the worst at medium
  row["terrain"]["by_kind"]["flat"]["yaw_rate_error"] = [0.0] * 5 + [0.07] + [1.0] * 4
  row["terrain"]["by_kind"]["slope"]["yaw_rate_error"] = [0.0] * 5 + [0.03] + [1.0] * 4
  assert ttw.worst_grid_errors(row) == (pytest.approx(0.02), pytest.approx(0.07))
  assert (tmp_path / "time_to_walk.png").stat().st_size > 1000


def test_time_to_walk_keeps_a_terrain_runs_mean_level_in_its_curve(tmp_path, monkeypatch):
  """A rough run's row keeps its mean terrain level per iteration (the issue's level over time) and a
  flat run's does not; curves.png draws both rows, the level panel from the rough one only."""
  ttw = bench_module("time_to_walk")
  flat = [{"elapsed_s": float(i), "track_lin": 0.1 * i, "approx_kl": 0.01, "clipfrac": 0.1,
           "action_std": 1.0, "lr": 1e-3, "fall_rate": 0.0} for i in range(3)]  # fmt: skip
  rough = [{**h, "terrain_level": 0.5 * i} for i, h in enumerate(flat)]
  assert "terrain_level" not in ttw.compact_curve(flat)
  curve = ttw.compact_curve(rough)
  assert curve["terrain_level"] == [0.0, 0.5, 1.0] and curve["track_lin"] == pytest.approx([0.0, 0.1, 0.2])
  missing = ttw.compact_curve([{"elapsed_s": 0.0}, rough[-1]])  # an iteration without a key keeps its place
  assert missing["lr"] == [None, 1e-3] and missing["terrain_level"] == [None, 1.0]
  long = [{**rough[0], "elapsed_s": 0.3 * i, "terrain_level": 1 / 3 + i} for i in range(2087)]
  c = ttw.compact_curve(long)  # a 600 s run's 2087 iterations: every 5th, the last, 5 digits
  assert len(c["elapsed_s"]) == 419 <= ttw.CURVE_POINTS and c["terrain_level"][:2] == [0.33333, 5.3333]
  assert c["elapsed_s"][-1] == pytest.approx(0.3 * 2086) and c["elapsed_s"][-2] == pytest.approx(0.3 * 2085)
  assert len(ttw.compact_curve(long[:2086])["elapsed_s"]) == 418  # 2085 = 5 x 417: the last is a 5th
  table = {"rows": {"flat": {"curve": ttw.compact_curve(flat)}, "rough": {"curve": curve}}}
  ttw.plot_curves(table, tmp_path / "curves.png")
  assert (tmp_path / "curves.png").stat().st_size > 1000

  # measure() puts both in the row: the training process and the suite stand in
  import subprocess

  from catwarp import suite

  kinds = [{**h, "elapsed_s": 30.0 * i, "terrain_level_flat": 0.5 * i} for i, h in enumerate(rough)]
  monkeypatch.setattr(ttw.subprocess, "run", lambda *a, **k: subprocess.CompletedProcess(a, 0, "", ""))
  monkeypatch.setattr(ttw, "summarize_run", lambda run_dir, wall: ({"iterations": 3}, kinds))
  monkeypatch.setattr(suite, "evaluate_suite", lambda *a, **k: {"passed": {"walks": False, "x": True},
                                                                 "cases": [], "wall_s": 1.0})  # fmt: skip
  args, _ = ttw.parse(["--task", "g1-rough", "--device", "cpu", "--out", str(tmp_path)])
  row = ttw.measure(args, [], 0, 60.0, tmp_path / "runs")
  assert row["curve"]["terrain_level"] == [0.0, 0.5, 1.0] and row["targets_met"] == 1
  assert [m["minute"] for m in row["curriculum"]["per_minute"]] == [0, 1]
  monkeypatch.setattr(ttw, "summarize_run", lambda run_dir, wall: ({}, flat))
  flat_row = ttw.measure(args, [], 0, 60.0, tmp_path / "runs")
  assert "curriculum" not in flat_row and "terrain_level" not in flat_row["curve"]


def test_levers_compares_variants_at_each_seed_and_budget(tmp_path, monkeypatch):
  levers = bench_module("levers")
  seen = []

  def fake_measure(args, train_args, seed, budget, runs):  # the turning lever halves the yaw error
    seen.append((tuple(train_args), seed, budget))
    yaw = 0.3 if not train_args else 0.15
    cases = [{"name": c.name, "v_xy_error": 0.04, "yaw_rate_error": yaw} for c in levers.time_to_walk.suite.GRID]
    cases.append({"name": "push 0.6", "push": 0.6, "falls_after_push": 0.0})
    return {"seed": seed, "budget_s": budget, "walks": False, "targets_met": 3, "iterations": 500,
            "env_steps_per_s_mean": 5.7e5, "training_wall_s": budget, "warmup_s": 1.0, "startup_s": 5.0,
            "stability": {"first_reached_s": 60.0, "max_drop_after_reached": 0.01, "approx_kl_median": 0.01},
            "cases": cases, "curve": {k: [0.0, 1.0] for k in levers.time_to_walk.CURVE_KEYS}}  # fmt: skip

  monkeypatch.setattr(levers.time_to_walk, "measure", fake_measure)
  argv = ["--variant", "base=", "--variant", "turns=--velocity.single-axis-fraction 0.3", "--seeds", "0", "1",
          "--budgets", "90", "--device", "cpu", "--out", str(tmp_path)]  # fmt: skip
  assert levers.main(argv) == 0
  assert seen == [
    ((), 0, 90),
    ((), 1, 90),
    (("--velocity.single-axis-fraction", "0.3"), 0, 90),
    (("--velocity.single-axis-fraction", "0.3"), 1, 90),
  ]
  result = json.loads((tmp_path / "levers.json").read_text())
  assert [(r["variant"], r["seed"], r["worst_yaw_rate_error"]) for r in result["rows"]] == [
    ("base", 0, 0.3), ("base", 1, 0.3), ("turns", 0, 0.15), ("turns", 1, 0.15)
  ]  # fmt: skip
  assert result["rows"][0]["falls_after_push_0.6"] == 0.0 and (tmp_path / "turns" / "time_to_walk.json").is_file()
  md = (tmp_path / "levers.md").read_text().splitlines()
  assert len(md) == 6 and md[4].startswith(
    "| turns | 0 | 90 s | no | 3 | 0.040 | 0.150 | 0.0% | 60 s | 0.010 | 500 | 570k |"
  )
  seen.clear()  # a second call resumes: nothing is measured again
  assert levers.main(argv) == 0 and seen == []
  with pytest.raises(SystemExit):
    levers.parse(["--variant", "noequals"])
  with pytest.raises(SystemExit):  # an unknown task: before any run starts
    levers.parse(["--task", "nope", "--variant", "base="])
  with pytest.raises(SystemExit):
    levers.time_to_walk.parse(["--task", "nope"])


def test_levers_on_rough_terrain_add_the_paper_kinds_verdict_and_the_final_level(tmp_path, monkeypatch):
  """levers.py --task g1-rough --keep-checkpoints: every run trains that task with its policy kept,
  and the table adds the verdict on the paper's four kinds and the curriculum's last mean level."""
  levers = bench_module("levers")
  seen = []

  def fake_measure(args, train_args, seed, budget, runs):
    seen.append((args.task, args.keep_checkpoints))
    beta = 0.1 if train_args else 0.0
    kinds = {
      k: {"v_xy_error": [0.03] * 10, "yaw_rate_error": [0.2 if beta else 0.05] * 10} for k in ("flat", "stairs_up")
    }
    return {"seed": seed, "budget_s": budget, "walks": False, "targets_met": 3, "iterations": 2000,
            "env_steps_per_s_mean": 3.4e5, "training_wall_s": budget, "warmup_s": 6.0, "startup_s": 12.0,
            "stability": {"first_reached_s": None, "max_drop_after_reached": None, "approx_kl_median": 0.01},
            "cases": [{"name": "push 0.6 rough", "push": 0.6, "falls_after_push": math.nan if beta else 0.03}],
            "terrain": {"medium_level": 5, "by_kind": kinds, "paper_kinds": {"passed": {"walks": not beta}}},
            "curriculum": {"per_minute": [{"minute": 0, "terrain_level": 0.6}, {"minute": 9, "terrain_level": 5.3 - beta}]},
            "curve": {k: [0.0, 1.0] for k in levers.time_to_walk.CURVE_KEYS}}  # fmt: skip

  monkeypatch.setattr(levers.time_to_walk, "measure", fake_measure)
  argv = ["--task", "g1-rough", "--keep-checkpoints", "--variant", "base=", "--variant", "sym01=--ppo.symmetry-coef 0.1",
          "--budgets", "600", "--device", "cpu", "--out", str(tmp_path)]  # fmt: skip
  assert levers.main(argv) == 0
  assert seen == [("g1-rough", True)] * 2
  rows = json.loads((tmp_path / "levers.json").read_text())["rows"]
  assert [(r["paper_kinds_walks"], r["final_level"], r["worst_yaw_rate_error"]) for r in rows] == [
    (True, 5.3, 0.05), (False, 5.2, 0.2)
  ]  # fmt: skip
  md = (tmp_path / "levers.md").read_text().splitlines()
  assert md[0].endswith("| paper's kinds | final level |") and md[3].endswith("| no | 5.20 |")
  assert "| 3.0% |" in md[2] and "| 0.200 | - | - | - | 2000 |" in md[3]  # no trial kicked: not measured


@pytest.mark.slow
def test_cold_start_measures_a_cold_and_a_warm_process(tmp_path):
  result = _run_script("cold_start", ["--task", "cartpole", "--nworld", "4", "--device", "cpu", "--workers", "0",
                                       "--iterations", "3", "--ppo.horizon", "4", "--ppo.minibatch-size", "8"], tmp_path)  # fmt: skip
  cold, warm = result["rows"]
  assert (cold["caches"], warm["caches"]) == ("cold", "warm") and cold["compile_workers"] == 0
  assert cold["iterations"] == warm["iterations"] == 3 and set(cold["startup_stages_s"]) == {
    "imports_s",
    "env_s",
    "runner_s",
  }
  assert cold["startup_stages_s"]["env_s"] > warm["startup_stages_s"]["env_s"]  # the empty kernel cache compiled
  assert set(cold["runner_stages_s"]) == {"policy_s", "ppo_s", "resume_s", "collector_s"}  # runner_s split
  assert cold["modules_compiled"] >= 10 and warm["modules_compiled"] == 0  # Warp's load lines, counted
  assert cold["bookkeeping_s"] > 0 and cold["training_s"] + cold["bookkeeping_s"] < cold["process_wall_s"]


@pytest.mark.slow
def test_terrain_regen_bench_times_the_whole_grid(tmp_path):
  """bench/terrain_regen.py run as a user runs it, on the CPU with a small grid: its JSON. Without
  --fine-kinds it times g1-rough's grid, the two stair kinds at the fine cells."""
  out = tmp_path / "regen.json"
  script = pathlib.Path(__file__).parents[1] / "bench" / "terrain_regen.py"
  small = ["--repeats", "2", "--levels", "1", "--resolution", "0.4", "--fine-resolution", "0.2", "--device", "cpu"]
  for fine, vertices in ((["--fine-kinds", "stairs_up"], 6 * 21 * 21 + 41 * 41), ([], 5 * 21 * 21 + 2 * 41 * 41)):
    proc = subprocess.run(
      [sys.executable, str(script), *small, *fine, "--out", str(out)], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    r = json.loads(out.read_text())
    assert r["warp_device"] == "cpu" and r["tiles"] == 7 and r["vertices"] == vertices and r["repeats"] == 2
    assert r["config"]["fine_kinds"] == (fine[1:] or ["stairs_down", "stairs_up"])
    assert 0 < r["ms_min"] <= r["ms_median"] <= r["ms_max"]
    assert set(r["versions"]) == {"warp", "mujoco", "mujoco_warp", "torch"}


def test_gpu_caches_pack_and_unpack_round_trip(tmp_path):
  """bench/gpu_caches.sh: the compile caches packed into parts come back file for file on another
  "machine" (another folder, its root named otherwise: the parts land under this machine's root),
  the exports name them, and a folder without parts is a one-line error."""
  script = str(pathlib.Path(__file__).parents[1] / "bench" / "gpu_caches.sh")
  src, dst = tmp_path / "a" / "kc2", tmp_path / "b" / "kcache"
  files = {"warp/wp_mod_abc/mod.sm90.cubin": b"\x7fELF" + bytes(range(256)) * 50, "inductor/fx/x.py": b"print(1)\n"}
  for name, data in files.items():
    (src / name).parent.mkdir(parents=True)
    (src / name).write_bytes(data)

  def sh(*args, root):
    return subprocess.run(
      ["bash", script, *args], capture_output=True, text=True, env={"PATH": "/usr/bin:/bin", "KCACHE_ROOT": str(root)}
    )

  env = sh("env", root=src)
  assert (
    env.returncode == 0
    and f"WARP_CACHE_PATH={src}/warp" in env.stdout
    and f"TORCHINDUCTOR_CACHE_DIR={src}/inductor" in env.stdout
  )
  assert sh("pack", str(tmp_path / "parts"), root=src).returncode == 0
  assert [p.name for p in (tmp_path / "parts").iterdir()] == ["kcache.part-00"]
  proc = sh("unpack", str(tmp_path / "parts"), root=dst)
  assert proc.returncode == 0, proc.stderr
  assert {str(p.relative_to(dst)): p.read_bytes() for p in dst.rglob("*") if p.is_file()} == files
  bad = sh("unpack", str(tmp_path / "none"), root=dst)
  assert bad.returncode == 2 and bad.stderr.strip() == f"gpu_caches: no kcache.part-* in {tmp_path / 'none'}"
  bad = sh("prebuild", str(tmp_path / "parts"), root=dst)
  assert bad.returncode == 2 and bad.stderr.strip() == "gpu_caches: prebuild needs at least one task"


@pytest.mark.slow
def test_gpu_caches_prebuild_keeps_what_it_had_and_check_finds_what_is_missing(tmp_path):
  """bench/gpu_caches.sh prebuild on parts that hold every file of cartpole (stand-ins: Warp skips a
  module whose files are there) and a module of a task no longer built compiles nothing, keeps
  cartpole's and drops the other; check then passes for cartpole and names g1-flat's missing modules."""
  import warp as wp

  from catwarp import prebuild
  from catwarp.cli import parse_prebuild

  script = str(pathlib.Path(__file__).parents[1] / "bench" / "gpu_caches.sh")
  root = tmp_path / "src" / "kcache"
  cache = root / "warp" / wp.config.version
  launched = prebuild.launched_modules(parse_prebuild(["cartpole"]).train)
  files = [path for m, dims in launched.items() for _, path in prebuild.cache_files(m, dims, (90,), cache)]
  for path in [*files, cache / "wp_gone_0000000" / "wp_gone_0000000.sm90.cubin"]:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"\x7fELF")
  (cache / "prebuild.json").write_text(json.dumps({"gone": {"archs": [90], "modules": ["wp_gone_0000000"]}}))

  def sh(*args):
    env = {"PATH": f"{pathlib.Path(sys.executable).parent}:/usr/bin:/bin", "KCACHE_ROOT": str(root)}
    return subprocess.run(["bash", script, *args], capture_output=True, text=True, env=env)

  parts = tmp_path / "parts"
  assert sh("pack", str(parts)).returncode == 0
  built = sh("prebuild", str(parts), "cartpole")
  assert built.returncode == 0, built.stderr
  idents = {path.parent.name for path in files}
  assert f"(0 files compiled now, {len(idents)} found there)" in built.stdout
  assert f"gpu_caches: {wp.config.version}: {len(idents)} modules kept, 1 dropped" in built.stdout
  out = tmp_path / "out"
  out.mkdir()
  subprocess.run(f"cat {parts}/kcache.part-* | xz -d | tar -x -C {out}", shell=True, check=True)
  got = out / "kcache" / "warp" / wp.config.version
  assert {d.name for d in got.iterdir() if d.is_dir()} == idents
  assert list(json.loads((got / "prebuild.json").read_text())) == ["cartpole"]
  ok = sh("check", str(parts), "cartpole")
  assert ok.returncode == 0 and ok.stdout.strip().startswith("prebuild --check: all "), ok.stdout + ok.stderr
  from catwarp.provenance import source_tree

  src = source_tree()  # the tree's commit travels beside the parts (a GPU machine's copy has no .git)
  if src is None:
    assert not (parts / "source").exists()
  else:
    assert (parts / "source").read_text().strip() == src["commit"] + ("+dirty" if src["dirty"] else "")
  lacking = sh("check", str(parts), "cartpole", "g1-flat")
  assert lacking.returncode == 1 and "kernel modules of g1-flat lack files for sm_90" in lacking.stdout
  assert sh("check", str(parts)).returncode == 2


@pytest.mark.slow
def test_sim2sim_bench_on_flat_ground_and_on_a_tile(tmp_path):
  """bench/sim2sim.py's table: every backend and case in the JSON; on a terrain task's tile an
  untrained policy falls in MuJoCo-Warp as in MuJoCo C (its falls come from the env's done flags:
  a fallen world's state is already its reset's)."""
  s2s = bench_module("sim2sim")
  flat_args = ["--checkpoint", str(WALKING_G1), "--seconds", "1.2", "--push-at-s", "1", "--out", str(tmp_path / "flat")]
  assert s2s.main(flat_args) == 0
  flat = json.loads((tmp_path / "flat" / "sim2sim.json").read_text())
  names = [r["backend"] for r in flat["results"]]
  assert names[0] == "MuJoCo-Warp" and "MuJoCo C, as trained, mesh colliders" in names and len(names) == 7
  for r in flat["results"]:
    assert len(r["cases"]) == 13 and r["summary"]["grid_falls"] == 0
    assert (r["summary"]["body_contact_s"] is None) == (r["backend"] == "MuJoCo-Warp")
  tiny = ["--env.nworld", "4", "--env.device", "cpu", "--ppo.horizon", "4", "--ppo.minibatch-size", "8", "--ppo.epochs", "1",
          "--ppo.actor-hidden", "16", "--ppo.critic-hidden", "16", "--run.no-console", "--run.max-iterations", "1",
          "--run.log-dir", str(tmp_path / "runs"), "--terrain.kinds", "slope", "stairs_up", "--terrain.levels", "3",
          "--terrain.tile-size", "2.0", "--terrain.platform", "0.5", "--terrain.border", "1.0"]  # fmt: skip
  assert main(["train", "g1-rough", *tiny]) == 0
  (run,) = (tmp_path / "runs").iterdir()
  args = ["--checkpoint", str(run), "--seconds", "2", "--push-at-s", "1", "--tile", "stairs_up:2", "slope:0",
          "--variants", "as-trained", "--out", str(tmp_path / "rough")]  # fmt: skip
  assert s2s.main(args) == 0
  rough = json.loads((tmp_path / "rough" / "tiles" / "stairs_up_L2.json").read_text())
  assert rough["tile"] == "stairs_up:2" and rough["task"] == rough["trained_on"] == "g1-rough"
  assert [r["backend"] for r in rough["results"]] == ["MuJoCo-Warp", "MuJoCo C, as trained"]
  warp, c = rough["results"][0]["summary"], rough["results"][1]["summary"]
  assert warp["grid_falls"] == c["grid_falls"] == 10  # an untrained policy: every case falls in both
  overview = json.loads((tmp_path / "rough" / "sim2sim.json").read_text())["tiles"]
  assert list(overview) == ["stairs_up:2", "slope:0"] and (tmp_path / "rough" / "tiles" / "slope_L0.json").exists()
  o = overview["stairs_up:2"]
  assert o["c_backend"] == "MuJoCo C, as trained" and o["cases"] == 13 and min(o["falls_warp"], o["falls_c"]) >= 10
  assert set(o["fall_in_one_only"]) <= {"push 0.3", "push 0.6", "push 1.0"}  # the grid falls in both
  for tiles, message in [(["slope:0", "ice:1"], "--tile ice:1: name KIND:LEVEL"), (["slope:3"], "LEVEL in 0..2")]:
    with pytest.raises(SystemExit, match=message):  # before any tile runs
      s2s.main(["--checkpoint", str(run), "--tile", *tiles, "--out", str(tmp_path / "bad")])
  assert not (tmp_path / "bad" / "tiles").exists()
  with pytest.raises(SystemExit, match=r"--tile: the policy's task \(g1-flat\) has no terrain"):
    s2s.main(["--checkpoint", str(WALKING_G1), "--tile", "slope:0", "--out", str(tmp_path / "flat_tile")])


def test_sim2sim_contacts_matches_contact_sets_and_counts_repeated_points():
  """Two contact lists are the same set when each contact has its own partner of the same geom
  pair within 2 mm; a point of one pair counted twice is a repeat."""
  sc = bench_module("sim2sim_contacts")
  a = [{"geoms": (0, 5), "pos": [0.0, 0.0, 0.0]}, {"geoms": (0, 6), "pos": [0.1, 0.0, 0.0]}]
  moved = [{"geoms": (0, 6), "pos": [0.1, 0.0015, 0.0]}, {"geoms": (0, 5), "pos": [0.0, 0.0, 0.001]}]
  assert sc.same_set(a, moved) and sc.same_set(moved, a)
  assert not sc.same_set(a, [a[0], {"geoms": (0, 6), "pos": [0.1, 0.003, 0.0]}])  # 3 mm away
  assert not sc.same_set(a, [a[0], {"geoms": (0, 7), "pos": [0.1, 0.0, 0.0]}])  # another pair
  twice = [a[0], {"geoms": (0, 5), "pos": [0.0005, 0.0, 0.0]}]
  assert not sc.same_set(a, twice) and not sc.same_set([a[0], a[0]], twice[:1])
  assert sc.same_set([a[0], a[0]], twice)  # each matched to its own partner
  assert sc.repeated(twice) == 1 and sc.repeated(a) == 0 and sc.repeated(twice + [a[1], a[0]]) == 2


@pytest.mark.slow
def test_sim2sim_contacts_where_contacts_agree_the_accelerations_do(tmp_path):
  """The walker on g1-rough's level-0 tiles for a few steps: every world's row is written, and where
  MuJoCo C and MuJoCo-Warp find the same contacts their accelerations agree to the solver's
  tolerance (0.5 rad/s^2 of joint accelerations of tens to hundreds)."""
  sc = bench_module("sim2sim_contacts")
  assert sc.main(["--levels", "0", "--worlds-per-kind", "1", "--steps", "5", "--out", str(tmp_path)]) == 0
  (level,) = json.loads((tmp_path / "sim2sim_contacts.json").read_text())["levels"]
  s, rows = level["summary"], level["worlds"]
  assert level["level"] == 0 and s["worlds"] == len(rows) == 7 and [r["kind"] for r in rows][:2] == ["flat", "perlin"]
  same = [r for r in rows if r["same_contacts"]]
  assert same and s["same_contacts"] == len(same)
  assert all(r["joint_qacc_diff"] < 0.5 and r["base_qacc_diff"] < 0.5 for r in same)
  assert all("c" in r and "warp" in r for r in rows if not r["same_contacts"])
  with pytest.raises(SystemExit, match="--levels: 10 is not a level"):
    sc.main(["--levels", "10", "--worlds-per-kind", "1", "--steps", "1", "--out", str(tmp_path)])
  with pytest.raises(SystemExit, match="--task: g1-flat has no terrain"):
    sc.main(["--task", "g1-flat", "--levels", "0", "--worlds-per-kind", "1", "--steps", "1", "--out", str(tmp_path)])


def _leaves(obj, prefix=""):
  import dataclasses

  if dataclasses.is_dataclass(obj):
    out = {}
    for f in dataclasses.fields(obj):
      out.update(_leaves(getattr(obj, f.name), f"{prefix}{f.name}."))
    return out
  return {prefix[:-1]: obj}


def test_ablation_features_change_only_their_own_options_from_the_papers_baseline():
  """Each case parses as `catwarp train g1-rough` would: the baseline has none of the six features,
  and every feature differs from it in exactly its own options."""
  from catwarp.cli import parse_train

  ab = bench_module("ablation")
  base = parse_train(["g1-rough", *ab.options("baseline", [])])
  assert base.ppo.lr_schedule == "fixed" and base.ppo.max_grad_norm is None and base.ppo.value_clip is None
  t = base.task
  assert t.pushes.mode == "schedule" and t.observation.critic_noise and not t.observation.privileged
  assert t.observation.noise  # the actor's noise stays: only the critic's copy is in question
  expected = {
    "bernoulli_pushes": {"task.pushes.mode": "bernoulli"},
    "privileged_critic": {"task.observation.privileged": True},
    "clean_critic": {"task.observation.critic_noise": False},
    "adaptive_lr": {"ppo.lr_schedule": "adaptive"},
    "linear_lr": {"ppo.lr_schedule": "linear"},
    "grad_clip_1.0": {"ppo.max_grad_norm": 1.0},
    "grad_clip_0.5": {"ppo.max_grad_norm": 0.5},
    "value_clip_0.2": {"ppo.value_clip": 0.2},
    "value_clip_0.1": {"ppo.value_clip": 0.1},
  }
  assert set(expected) | {"baseline"} == set(ab.FEATURES)
  b = _leaves(base)
  for feature, diff in expected.items():
    leaves = _leaves(parse_train(["g1-rough", *ab.options(feature, ["--env.nworld", "8"])]))
    changed = {k: v for k, v in leaves.items() if v != b[k]}
    assert changed == {**diff, "env.nworld": 8}, feature  # the user's extra options come last


def test_ablation_tables_resumes_and_draws_figures_3_and_4(tmp_path, monkeypatch):
  ab = bench_module("ablation")
  calls = []

  def fake_measure(args, train_args, feature, seed, runs):  # the privileged critic returns twice the baseline's
    calls.append((feature, seed))
    ret = {"baseline": 100.0, "privileged_critic": 200.0}[feature] + seed
    return {"feature": feature, "seed": seed, "episode_return": ret, "track_lin": ret / 1000, "falls": 0.1,
            "medium_falls": 0.05 * seed, "walks": feature != "baseline", "iterations": 3, "late_ramp": [0.2, 0.7],
            "curve": {"progress": [0.0, 0.5, 1.0], "track_lin": [0.0, 0.3, ret / 1000]}}  # fmt: skip

  monkeypatch.setattr(ab, "measure", fake_measure)
  argv = ["--features", "baseline", "privileged_critic", "--seeds", "0", "2", "--out", str(tmp_path), "--device", "cpu"]
  assert ab.main(argv) == 0
  assert calls == [("baseline", 0), ("privileged_critic", 0), ("baseline", 2), ("privileged_critic", 2)]
  table = json.loads((tmp_path / "ablation.json").read_text())
  priv = table["features"]["privileged_critic"]
  assert priv["episode_return"] == {"mean": pytest.approx(201.0), "std": pytest.approx(1.0)}
  assert priv["episode_return_vs_baseline"]["mean"] == pytest.approx(201.0 / 101.0)
  assert table["features"]["baseline"]["walks"] == 0 and priv["walks"] == 2
  assert "| privileged_critic | 2 | 201.0 ± 1.0 | 1.99 ± 0.01 |" in (tmp_path / "ablation.md").read_text()
  assert (tmp_path / "fig3.png").stat().st_size > 1000 and (tmp_path / "fig4.png").stat().st_size > 1000
  calls.clear()  # a second call measures only what is missing
  assert ab.main(argv[:5] + ["1"] + argv[5:]) == 0
  assert calls == [("baseline", 1), ("privileged_critic", 1)]
  with pytest.raises(SystemExit, match="other settings"):  # another budget is another study
    ab.main(argv + ["--budget-s", "60"])


def argv_logging_python(tmp_path: pathlib.Path) -> dict:
  """An environment whose python3 is a stub that appends its argv to tmp_path/argv, one line a call:
  what bench/gpu_evidence.sh's phases would run, without running it."""
  stub = tmp_path / "bin" / "python3"
  stub.parent.mkdir()
  stub.write_text('#!/bin/sh\necho "$@" >> "$ARGV_LOG"\n')
  stub.chmod(0o755)
  return {**__import__("os").environ, "PATH": f"{stub.parent}:/usr/bin:/bin", "ARGV_LOG": str(tmp_path / "argv")}


def test_a_poll_after_the_phases_waits_for_the_packed_caches(tmp_path):
  """lease_poll.sh: once steps.txt says the phases are done, it waits for JOBDONE (the caches packed)
  and brings kcache.part-* back; before that it brings the output folder without waiting."""
  script = pathlib.Path(__file__).parents[1] / "bench/lease_poll.sh"
  gout, kc, out = tmp_path / "gout", tmp_path / "kc", tmp_path / "out"
  for d in (gout, kc, out):
    d.mkdir()
  env = {**os.environ, "GOUT": str(gout), "KC": str(kc), "OUT": str(out), "JOBDONE_WAIT": "20"}
  (gout / "steps.txt").write_text("== 19:10:35 rough\n")
  proc = subprocess.run(["bash", str(script), "0"], env=env, capture_output=True, text=True, timeout=60)
  assert proc.returncode == 0 and (out / "gout.tgz").is_file() and not list(out.glob("kcache.part-*"))
  (gout / "steps.txt").write_text("== 19:10:35 rough\n== 19:34:18 done: rough; failed: none\n")
  packer = subprocess.Popen(["bash", "-c", f"sleep 2; echo x > {kc}/kcache.part-00; echo JOBDONE >> {gout}/steps.txt"])
  t0 = time.monotonic()
  proc = subprocess.run(["bash", str(script), "0"], env=env, capture_output=True, text=True, timeout=60)
  packer.wait()
  assert proc.returncode == 0 and "JOBDONE" in proc.stdout and 1.5 < time.monotonic() - t0 < 15
  assert (out / "kcache.part-00").read_text() == "x\n"
  with tarfile.open(out / "gout.tgz") as tar:
    assert "gout/steps.txt" in tar.getnames()


def test_lease_stop_stops_the_job_by_its_process_group_and_spares_its_caller(tmp_path):
  """lease_stop.sh: a job started under setsid records its process group (lease_job.sh's own line)
  and lease_stop.sh ends it with its children, leaving its caller alone (a `pkill -f` from a `run`
  call killed the call's shell); without a job it says so and fails."""
  root = pathlib.Path(__file__).parents[1]
  (line,) = [ln for ln in (root / "bench/lease_job.sh").read_text().splitlines() if "JOB_PID" in ln]
  pidfile, gout = tmp_path / "job.pid", tmp_path / "gout"
  gout.mkdir()
  env = {**os.environ, "JOB_PID": str(pidfile), "GOUT": str(gout), "STOP_WAIT": "5"}
  job = subprocess.Popen(["setsid", "bash", "-c", f"{line}; sleep 300 & sleep 300"], env=env)
  for _ in range(100):
    if pidfile.is_file() and pidfile.read_text().strip():
      break
    time.sleep(0.05)
  pgid = int(pidfile.read_text())
  assert pgid == job.pid
  stop = subprocess.run(
    ["bash", str(root / "bench/lease_stop.sh")], env=env, capture_output=True, text=True, timeout=30
  )
  assert stop.returncode == 0 and f"job {pgid} stopped" in stop.stdout
  assert job.wait(timeout=10) != 0
  with pytest.raises(ProcessLookupError):  # the backgrounded sleep went with it
    os.killpg(pgid, 0)
  assert "stopped: lease_stop.sh" in (gout / "steps.txt").read_text() and not pidfile.exists()
  again = subprocess.run(
    ["bash", str(root / "bench/lease_stop.sh")], env=env, capture_output=True, text=True, timeout=30
  )
  assert again.returncode == 1 and "no job started" in again.stdout
  # a job not started under setsid leads no group of its own: it writes no id to be stopped by
  subprocess.run(["bash", "-c", line], env=env, check=False, timeout=30)
  assert not pidfile.exists()


def test_a_poll_brings_back_the_policies_of_a_rough_levers_screen(tmp_path):
  """lease_poll.sh: the roughlevers phase's policies, one per variant and run, as rough_levers.tgz."""
  script = pathlib.Path(__file__).parents[1] / "bench/lease_poll.sh"
  gout, kc, out = tmp_path / "gout", tmp_path / "kc", tmp_path / "out"
  for d in (kc, out):
    d.mkdir()
  names = [f"rough_levers/{v}/runs/seed0_budget600/model.pt" for v in ("base", "sym01")]
  for name in names:
    (gout / name).parent.mkdir(parents=True)
    (gout / name).write_text("x")
  (gout / "steps.txt").write_text("== 06:00:00 job: roughlevers\n== 06:00:01 roughlevers\n")
  env = {**os.environ, "GOUT": str(gout), "KC": str(kc), "OUT": str(out)}
  proc = subprocess.run(["bash", str(script), "0"], env=env, capture_output=True, text=True, timeout=60)
  assert proc.returncode == 0, proc.stderr
  with tarfile.open(out / "rough_levers.tgz") as tar:
    assert sorted(tar.getnames()) == names
  with tarfile.open(out / "gout.tgz") as tar:  # the output folder without its checkpoints
    assert not [n for n in tar.getnames() if n.endswith(".pt")]


def test_a_poll_after_a_second_job_start_reads_only_that_jobs_steps(tmp_path):
  """lease_poll.sh: after a second lease_job.sh start (its own "job:" line), the first job's
  `done:` and JOBDONE neither make the poll wait nor bring the first job's caches back as the
  second's; the second job's JOBDONE does."""
  script = pathlib.Path(__file__).parents[1] / "bench/lease_poll.sh"
  gout, kc, out = tmp_path / "gout", tmp_path / "kc", tmp_path / "out"
  for d in (gout, kc, out):
    d.mkdir()
  (kc / "kcache.part-00").write_text("x\n")
  first = (
    "== 13:47:20 job: boxs\n== 13:47:27 boxs\n== 14:09:15 boxs rc=0\n== 14:09:15 done: boxs; failed: none\nJOBDONE\n"
  )
  (gout / "steps.txt").write_text(first + "== 14:09:40 job: roughcost\n== 14:09:50 roughcost\n")
  env = {**os.environ, "GOUT": str(gout), "KC": str(kc), "OUT": str(out), "JOBDONE_WAIT": "20"}
  t0 = time.monotonic()
  proc = subprocess.run(["bash", str(script), "0"], env=env, capture_output=True, text=True, timeout=60)
  assert proc.returncode == 0, proc.stderr
  assert time.monotonic() - t0 < 10 and not list(out.glob("kcache.part-*"))
  assert "== 14:09:50 roughcost" in proc.stdout  # the whole file is still printed
  with (gout / "steps.txt").open("a") as f:
    f.write("== 14:11:53 roughcost rc=0\n== 14:11:53 done: roughcost; failed: none\nJOBDONE\n")
  proc = subprocess.run(["bash", str(script), "0"], env=env, capture_output=True, text=True, timeout=60)
  assert proc.returncode == 0 and (out / "kcache.part-00").read_text() == "x\n"


def test_the_rough_phase_saves_often_and_resumes_what_a_last_lease_left(tmp_path):
  """bench/gpu_evidence.sh rough: train_eval.py with a checkpoint every 25 iterations, and with
  --run.resume ROUGH_RESUME only when that file is there (python3 is a stub that logs its argv)."""
  root = pathlib.Path(__file__).parents[1]
  env = argv_logging_python(tmp_path)
  ckpt = tmp_path / "rough.pt"
  for present in (False, True):
    if present:
      ckpt.write_bytes(b"x")
    out = tmp_path / f"out{int(present)}"
    run = subprocess.run(["bash", "bench/gpu_evidence.sh", str(out), "rough"], cwd=root, capture_output=True,
                         text=True, env={**env, "ROUGH_RESUME": str(ckpt), "ROUGH_S": "60"})  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert "rough rc=0" in (out / "steps.txt").read_text()
  first, second = (tmp_path / "argv").read_text().splitlines()
  for line in (first, second):
    assert line.startswith("bench/train_eval.py --task g1-rough") and "--max-time-s 60" in line
    assert "--run.save-interval 25" in line
  assert "--run.resume" not in first and f"--run.resume {ckpt}" in second


def test_the_box_phase_trains_then_reads_the_terms_of_its_policy(tmp_path):
  """bench/gpu_evidence.sh box: train_eval.py on g1-box with BOX_S and BOX_ARGS, then box_terms.py on
  the checkpoint that run leaves (python3 is a stub that logs its argv)."""
  root = pathlib.Path(__file__).parents[1]
  env = argv_logging_python(tmp_path)
  out = tmp_path / "out"
  run = subprocess.run(["bash", "bench/gpu_evidence.sh", str(out), "box"], cwd=root, capture_output=True, text=True,
                       env={**env, "BOX_S": "90", "BOX_ARGS": "--box.variety-from 0.4 --box.long-share 0.3"})  # fmt: skip
  assert run.returncode == 0, run.stderr
  assert "box rc=0" in (out / "steps.txt").read_text()
  train, terms = (tmp_path / "argv").read_text().splitlines()
  assert train.startswith("bench/train_eval.py --task g1-box") and "--max-time-s 90" in train
  assert "--box.variety-from 0.4 --box.long-share 0.3" in train and f"--out {out / 'g1_box'}" in train
  assert (
    terms
    == f"bench/box_terms.py --checkpoint {out / 'g1_box' / 'run' / 'model.pt'} --trials 256 --out {out / 'g1_box' / 'terms'}"
  )
  # BOX_EVAL=0: the training only, told not to evaluate; neither the cases nor the terms run
  out = tmp_path / "out_noeval"
  (tmp_path / "argv").unlink()
  run = subprocess.run(["bash", "bench/gpu_evidence.sh", str(out), "box"], cwd=root, capture_output=True, text=True,
                       env={**env, "BOX_S": "90", "BOX_EVAL": "0"})  # fmt: skip
  assert run.returncode == 0, run.stderr
  assert "box rc=0" in (out / "steps.txt").read_text()
  (train,) = (tmp_path / "argv").read_text().splitlines()
  assert train.startswith("bench/train_eval.py --task g1-box") and " --no-eval " in train


def test_the_boxs_phase_trains_each_seed_on_its_own_card_in_waves(tmp_path):
  """bench/gpu_evidence.sh boxs: one g1-box run per seed of BOX_SEEDS with --env.seed and its own
  folder, each on one card of CUDA_VISIBLE_DEVICES, no more at once than there are cards (python3 is
  a stub that logs the card it was given and its argv)."""
  root = pathlib.Path(__file__).parents[1]
  env = argv_logging_python(tmp_path)
  stub = tmp_path / "bin" / "python3"
  stub.write_text(
    '#!/bin/sh\necho "$CUDA_VISIBLE_DEVICES|$(date +%s.%N)|$@" >> "$ARGV_LOG"\n'
    'case "$*" in *train_eval*) sleep 1;; esac\n'
  )
  out = tmp_path / "out"
  run = subprocess.run(["bash", "bench/gpu_evidence.sh", str(out), "boxs"], cwd=root, capture_output=True, text=True,
                       env={**env, "CUDA_VISIBLE_DEVICES": "3,5", "BOX_SEEDS": "1 2 4", "BOX_S": "90", "BOX_EVAL": "0"})  # fmt: skip
  assert run.returncode == 0, run.stderr
  assert "boxs rc=0" in (out / "steps.txt").read_text()
  rows = [line.split("|") for line in (tmp_path / "argv").read_text().splitlines()]
  assert len(rows) == 3 and all(a.startswith("bench/train_eval.py --task g1-box") for _, _, a in rows)
  by_seed = {a.split("--env.seed ")[1].split()[0]: (card, float(t), a) for card, t, a in rows}
  assert sorted(by_seed) == ["1", "2", "4"]
  for seed, (_, _, argv) in by_seed.items():
    assert f"--out {out / f'g1_box_seed{seed}'}" in argv and "--max-time-s 90" in argv and " --no-eval " in argv
  assert {by_seed["1"][0], by_seed["2"][0]} == {"3", "5"} and by_seed["4"][0] == "3"
  # the third seed starts once the first wave (one run a card) has ended
  assert by_seed["4"][1] - max(by_seed["1"][1], by_seed["2"][1]) > 0.9
  # a failed seed fails the phase, and the others still run
  stub.write_text('#!/bin/sh\necho "$@" >> "$ARGV_LOG"\ncase "$*" in *"seed 2"*) exit 1;; esac\n')
  (tmp_path / "argv").unlink()
  out = tmp_path / "out_failed"
  run = subprocess.run(["bash", "bench/gpu_evidence.sh", str(out), "boxs"], cwd=root, capture_output=True, text=True,
                       env={**env, "CUDA_VISIBLE_DEVICES": "0", "BOX_S": "90", "BOX_EVAL": "0"})  # fmt: skip
  assert run.returncode != 0 and "boxs rc=1" in (out / "steps.txt").read_text()
  assert len((tmp_path / "argv").read_text().splitlines()) == 2  # BOX_SEEDS' default: 1 and 2


def test_a_poll_brings_back_each_box_seeds_checkpoint(tmp_path):
  """lease_poll.sh: the boxs phase's checkpoints come back as box_seedS.pt beside gout.tgz, the
  ttwrough phase's in ttw_rough.tgz."""
  script = pathlib.Path(__file__).parents[1] / "bench/lease_poll.sh"
  gout, kc, out = tmp_path / "gout", tmp_path / "kc", tmp_path / "out"
  for d in (kc, out):
    d.mkdir()
  for seed in (1, 2):
    (gout / f"g1_box_seed{seed}" / "run").mkdir(parents=True)
    (gout / f"g1_box_seed{seed}" / "run" / "model.pt").write_text(f"seed {seed}")
    (gout / "ttw_rough" / "runs" / f"seed{seed}_budget600").mkdir(parents=True)
    (gout / "ttw_rough" / "runs" / f"seed{seed}_budget600" / "model.pt").write_text(f"rough {seed}")
  (gout / "steps.txt").write_text("== 10:00:00 boxs\n")
  env = {**os.environ, "GOUT": str(gout), "KC": str(kc), "OUT": str(out)}
  proc = subprocess.run(["bash", str(script), "0"], env=env, capture_output=True, text=True, timeout=60)
  assert proc.returncode == 0, proc.stderr
  assert (out / "box_seed1.pt").read_text() == "seed 1" and (out / "box_seed2.pt").read_text() == "seed 2"
  with tarfile.open(out / "gout.tgz") as tar:
    assert not [n for n in tar.getnames() if n.endswith(".pt")]
  with tarfile.open(out / "ttw_rough.tgz") as tar:
    assert sorted(tar.getnames()) == [f"ttw_rough/runs/seed{s}_budget600/model.pt" for s in (1, 2)]


def test_the_speed_phase_times_the_tree_then_the_old_one_with_its_own_flags(tmp_path):
  """bench/gpu_evidence.sh speed: the working tree's throughput bench, then the old tree's from its
  site folder (bench/old_site.sh's), with OLD_ARGS added to the old one only (python3 is a stub)."""
  root = pathlib.Path(__file__).parents[1]
  env = argv_logging_python(tmp_path)
  pack = tmp_path / "old.tgz"
  with tarfile.open(pack, "w:gz") as tar:
    for d in ("catwarp", "kernels", "robots", "tasks"):
      info = tarfile.TarInfo(d)
      info.type = tarfile.DIRTYPE
      tar.addfile(info)
  site = tmp_path / "site_old"
  run = subprocess.run(["bash", "bench/gpu_evidence.sh", str(tmp_path / "out"), "speed"], cwd=root, capture_output=True,
                       text=True, env={**env, "VARIANT_NWORLD": "64", "OLD_PACK": str(pack), "OLD_SITE": str(site),
                                       "OLD_ARGS": "--ppo.compile on"})  # fmt: skip
  assert run.returncode == 0, run.stderr
  new, old = (tmp_path / "argv").read_text().splitlines()
  assert new.startswith("-m catwarp.cli bench throughput --nworld 64") and "--ppo.compile" not in new
  assert old.startswith("-m catwarp.cli bench throughput --nworld 64") and "--no-baseline --ppo.compile on --out" in old
  assert (site / "catwarp" / "kernels").is_dir()


def test_the_roughcost_phase_times_rough_beside_flat_and_each_lever(tmp_path):
  """bench/gpu_evidence.sh roughcost: the throughput bench on g1-rough and g1-flat, the regeneration,
  then g1-rough at each ROUGHCOST_RES cell, with each ROUGHCOST_BROADPHASE, with the G1's arm
  colliders (ROUGHCOST_ARMS) and at each ROUGHCOST_POOL (none by default; python3 is a stub)."""
  root = pathlib.Path(__file__).parents[1]
  env = argv_logging_python(tmp_path)
  out = tmp_path / "out"
  run = subprocess.run(["bash", "bench/gpu_evidence.sh", str(out), "roughcost"], cwd=root, capture_output=True,
                       text=True, env={**env, "VARIANT_NWORLD": "64"})  # fmt: skip
  assert run.returncode == 0, run.stderr
  lines = (tmp_path / "argv").read_text().splitlines()
  assert len(lines) == 7
  rough, flat, regen, res, regen_res, sap, arms = lines
  assert rough.startswith("-m catwarp.cli bench throughput --task g1-rough --nworld 64")
  assert flat.startswith("-m catwarp.cli bench throughput --task g1-flat")
  assert regen.startswith("bench/terrain_regen.py") and "--resolution 0.05" in regen_res
  assert "--task-options=--terrain.resolution 0.05" in res
  assert "--task g1-rough --broadphase sap_tile --nworld 64" in sap
  assert f"--out {out / 'throughput_g1-rough_sap_tile.json'}" in sap
  assert "--task g1-rough --task-options=--robot.arm-contacts --nworld 64" in arms
  assert f"--out {out / 'throughput_g1-rough_arms.json'}" in arms
  (tmp_path / "argv").unlink()  # every lever left out
  run = subprocess.run(["bash", "bench/gpu_evidence.sh", str(tmp_path / "out2"), "roughcost"], cwd=root, capture_output=True,
                       text=True, env={**env, "ROUGHCOST_RES": "", "ROUGHCOST_BROADPHASE": "", "ROUGHCOST_ARMS": "0"})  # fmt: skip
  assert run.returncode == 0 and len((tmp_path / "argv").read_text().splitlines()) == 3
  (tmp_path / "argv").unlink()  # two pools
  run = subprocess.run(["bash", "bench/gpu_evidence.sh", str(tmp_path / "out3"), "roughcost"], cwd=root, capture_output=True,
                       text=True, env={**env, "ROUGHCOST_RES": "", "ROUGHCOST_BROADPHASE": "", "ROUGHCOST_ARMS": "0",
                                       "ROUGHCOST_POOL": "48:128 24:96"})  # fmt: skip
  pools = (tmp_path / "argv").read_text().splitlines()[3:]
  assert run.returncode == 0 and [p.split("--out ")[1].split()[0] for p in pools] == [
    str(tmp_path / "out3" / "throughput_g1-rough_pool48_128.json"),
    str(tmp_path / "out3" / "throughput_g1-rough_pool24_96.json"),
  ]
  assert "--nconmax 48 --njmax 128" in pools[0] and "--nconmax 24 --njmax 96" in pools[1]


def test_the_roughft_phase_starts_g1_rough_from_the_kept_walker(tmp_path):
  """bench/gpu_evidence.sh roughft: train_eval.py on g1-rough with the tests' g1-flat walker as
  --run.init-actor (a path of the repository that the lease copies) and a critic warm-up."""
  root = pathlib.Path(__file__).parents[1]
  env = argv_logging_python(tmp_path)
  run = subprocess.run(["bash", "bench/gpu_evidence.sh", str(tmp_path / "out"), "roughft"], cwd=root,
                       capture_output=True, text=True, env={**env, "ROUGHFT_S": "90", "ROUGHFT_WARMUP": "7"})  # fmt: skip
  assert run.returncode == 0, run.stderr
  assert "roughft rc=0" in (tmp_path / "out" / "steps.txt").read_text()
  (line,) = (tmp_path / "argv").read_text().splitlines()
  assert line.startswith("bench/train_eval.py --task g1-rough") and "--max-time-s 90" in line
  assert "--run.init-actor tests/data/g1_flat_walking --ppo.critic-warmup-iterations 7" in line
  assert (root / "tests" / "data" / "g1_flat_walking" / "model.pt").is_file()
  assert f"--out {tmp_path / 'out' / 'g1_rough_ft'}" in line


@pytest.mark.slow
def test_the_gpu_phases_pytest_runs_without_xdist():
  """bench/gpu_evidence.sh's `tests` phase runs pytest on a staged image without pytest-xdist: the
  conftest's xdist hook must not stop it (pytest refuses a conftest hook that no plugin declares)."""
  root = pathlib.Path(__file__).parents[1]
  cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:xdist", "-p", "no:cacheprovider", "tests/test_gae.py"]
  env = {k: v for k, v in __import__("os").environ.items() if not k.startswith("PYTEST_XDIST")}
  proc = subprocess.run(cmd, cwd=root, capture_output=True, text=True, env=env)
  assert proc.returncode == 0 and " passed" in proc.stdout, proc.stdout[-2000:] + proc.stderr[-2000:]


def test_cold_start_on_given_caches_runs_on_a_copy_and_leaves_them(tmp_path, monkeypatch):
  """--caches DIR (a lease's prebuilt binaries): one process per --workers value on a copy of DIR's
  warp/ and inductor/ folders, counted, with DIR untouched; a DIR without warp/ is refused."""
  cold_start = bench_module("cold_start")
  given = tmp_path / "kcache"
  for rel in ("warp/1.19.0/a/a.sm90.cubin", "warp/1.19.0/b/b.sm90.ptx", "warp/1.19.0/b/b.meta", "inductor/fx/x"):
    (given / rel).parent.mkdir(parents=True, exist_ok=True)
    (given / rel).write_text(rel)
  seen = []

  def one_run(args, train_args, workers, caches, run, prefetch):
    seen.append((workers, prefetch, sorted(str(f.relative_to(caches)) for f in caches.rglob("*") if f.is_file())))
    (caches / "warp" / "1.19.0" / "c.sm90.cubin").write_text("compiled by the run")  # a run fills its caches
    return {"process_wall_s": 1.0, "startup_stages_s": {"env_s": 0.5}, "warmup_s": 0.1, "modules_compiled": 1}

  monkeypatch.setattr(cold_start, "one_run", one_run)
  out = str(tmp_path / "out")
  assert cold_start.main(["--workers", "0", "8", "--prefetch", "1", "0", "--caches", str(given), "--out", out]) == 0
  files = ["inductor/fx/x", "warp/1.19.0/a/a.sm90.cubin", "warp/1.19.0/b/b.meta", "warp/1.19.0/b/b.sm90.ptx"]
  # each process on a fresh copy, not on what the last one filled; --prefetch values inside each --workers one
  assert seen == [(0, 1, files), (0, 0, files), (8, 1, files), (8, 0, files)]
  rows = json.loads((tmp_path / "out" / "cold_start.json").read_text())["rows"]
  assert [(r["compile_workers"], r["prefetch_imports"], r["caches"], r["cuda_binaries_given"]) for r in rows] == [
    (0, 1, "given", 2),
    (0, 0, "given", 2),
    (8, 1, "given", 2),
    (8, 0, "given", 2),
  ]
  assert sorted(str(f.relative_to(given)) for f in given.rglob("*") if f.is_file()) == files  # DIR as it was
  (tmp_path / "bare").mkdir()
  for bad in (["--caches", str(tmp_path / "bare")], ["--caches", str(given), "--prebuilt"], ["--prefetch", "2"]):
    with pytest.raises(SystemExit):
      cold_start.parse(bad)


def test_fan_out_runs_one_job_per_gpu_at_a_time_and_reports_each_end(tmp_path):
  common = bench_module("common")
  script = (
    "import os, sys, time; f = open(sys.argv[1], 'w'); f.write(os.environ['CUDA_VISIBLE_DEVICES'] + ' ' + "
    "repr(time.time())); f.flush(); time.sleep(float(sys.argv[3])); f.write(' ' + repr(time.time())); "
    "print('last words'); sys.exit(int(sys.argv[2]))"
  )
  jobs = {f"j{i}": [sys.executable, "-c", script, str(tmp_path / f"j{i}.txt"), "3" if i == 2 else "0", "0.3"]
          for i in range(5)}  # fmt: skip
  done = []
  codes = common.fan_out(jobs, ["7", "9"], tmp_path / "logs", lambda n, rc: done.append((n, rc)), poll_s=0.02)
  assert codes == {"j0": 0, "j1": 0, "j2": 3, "j3": 0, "j4": 0} and sorted(done) == sorted(codes.items())
  spans = {}
  for name in jobs:
    gpu, start, end = (tmp_path / f"{name}.txt").read_text().split()
    spans[name] = (gpu, float(start), float(end))
  assert {g for g, _, _ in spans.values()} == {"7", "9"}
  for a in spans.values():  # never two jobs on one GPU, nor more jobs than GPUs, at once
    assert sum(1 for b in spans.values() if b[1] <= a[1] < b[2]) <= 2
    assert all(not (b[1] < a[1] < b[2]) for b in spans.values() if b is not a and b[0] == a[0])
  first = sorted(spans, key=lambda n: spans[n][1])
  assert set(first[:2]) == {"j0", "j1"} and first[-1] == "j4"  # in the order given
  assert common.last_line(tmp_path / "logs" / "j2.log") == "last words"

  def stop(name, rc):  # a sweep that fails while merging a row: the job still running does not outlive it
    raise RuntimeError("merge failed")

  # the quick job ends once the slow one has written its start (a loaded machine may start it late)
  started = ("import os, sys, time; t = time.time()\nwhile time.time() - t < 60 and not "
             "(os.path.exists(sys.argv[1]) and os.path.getsize(sys.argv[1])): time.sleep(0.01)")  # fmt: skip
  slow = {"quick": [sys.executable, "-c", started, str(tmp_path / "s.txt")],
          "slow": [sys.executable, "-c", script, str(tmp_path / "s.txt"), "0", "60"]}  # fmt: skip
  with pytest.raises(RuntimeError, match="merge failed"):
    common.fan_out(slow, ["0", "1"], tmp_path / "logs", stop, poll_s=0.02)
  assert len((tmp_path / "s.txt").read_text().split()) == 2  # started, never finished


def test_gpu_slots_read_the_visible_devices(monkeypatch):
  common = bench_module("common")
  monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "2,5")
  assert (
    common.gpu_slots("all") == ["2", "5"] and common.gpu_slots("1") == ["2"] and common.gpu_slots("2") == ["2", "5"]
  )
  with pytest.raises(SystemExit, match="--gpus 3: only 2 GPU"):
    common.gpu_slots("3")
  with pytest.raises(SystemExit, match="--gpus: expected"):
    common.gpu_slots("0")


def _in_process_fan_out(main, fail=()):
  """fan_out's stand-in for a sweep's --gpus: each job (the bench script on one part, on one GPU) runs
  here through `main`, one after the other; a job named in `fail` exits 1 with a last log line."""
  started = []

  def fake(jobs, gpus, logs, on_done=None, poll_s=0.5):
    logs.mkdir(parents=True, exist_ok=True)
    assert len(gpus) > 1
    for name, argv in jobs.items():
      started.append((name, argv))
      assert argv[0] == sys.executable and argv[argv.index("--gpus") + 1] == "1"
      if name in fail:
        (logs / f"{name}.log").write_text("Traceback\nRuntimeError: CUDA error: out of memory\n")
        rc = 1
      else:
        rc = main(argv[2:])
      on_done(name, rc)

  return fake, started


def test_ablation_spreads_its_runs_over_the_gpus_and_merges_each(tmp_path, monkeypatch):
  ab = bench_module("ablation")
  monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "0,1")
  calls = []

  def fake_measure(args, train_args, feature, seed, runs):
    calls.append((feature, seed, tuple(train_args)))
    (runs / ab.row_key(feature, seed)).mkdir(parents=True)
    (runs / ab.row_key(feature, seed) / "model.pt").write_bytes(b"policy")
    ret = {"baseline": 100.0, "privileged_critic": 200.0}[feature] + seed
    return {"feature": feature, "seed": seed, "episode_return": ret, "track_lin": ret / 1000, "falls": 0.1,
            "medium_falls": 0.0, "walks": True, "iterations": 3, "late_ramp": [0.2, 0.7],
            "curve": {"progress": [0.0, 1.0], "track_lin": [0.0, ret / 1000]}}  # fmt: skip

  monkeypatch.setattr(ab, "measure", fake_measure)
  fake, started = _in_process_fan_out(ab.main, fail={"privileged_critic_seed1"})
  monkeypatch.setattr(ab, "fan_out", fake)
  argv = ["--features", "baseline", "privileged_critic", "--seeds", "0", "1", "--budget-s", "30", "--out",
          str(tmp_path), "--device", "cpu", "--gpus", "all", "--ppo.lr", "1e-3"]  # fmt: skip
  with pytest.raises(SystemExit, match=r"1 run\(s\) failed.*privileged_critic_seed1 \(exit 1: RuntimeError: CUDA"):
    ab.main(argv)
  names = ["baseline_seed0", "privileged_critic_seed0", "baseline_seed1", "privileged_critic_seed1"]
  assert [n for n, _ in started] == names  # seed by seed
  job = dict(started)["baseline_seed1"]  # each job: one case, the study's settings, the user's train options
  assert job[job.index("--features") + 1 : job.index("--features") + 4] == ["baseline", "--seeds", "1"]
  assert float(job[job.index("--budget-s") + 1]) == 30.0 and job[-2:] == ["--ppo.lr", "1e-3"]
  assert calls == [
    (f, s, ("--ppo.lr", "1e-3")) for f, s in [("baseline", 0), ("privileged_critic", 0), ("baseline", 1)]
  ]
  table = json.loads((tmp_path / "ablation.json").read_text())
  assert sorted(table["rows"]) == sorted(names[:3]) and table["train_args"] == ["--ppo.lr", "1e-3"]
  assert table["features"]["privileged_critic"]["episode_return"]["mean"] == 200.0
  for k in names[:3]:  # each run's folder is where a serial study leaves it, its checkpoint dropped
    assert (tmp_path / "runs" / k).is_dir() and not (tmp_path / "runs" / k / "model.pt").exists()
    assert not (tmp_path / "parts" / k).exists()
  calls.clear()  # again: only the failed case is left, run here (one case needs no spreading)
  started.clear()
  assert ab.main(argv) == 0 and calls == [("privileged_critic", 1, ("--ppo.lr", "1e-3"))] and started == []
  assert not (tmp_path / "parts").exists()


def test_time_to_walk_spreads_its_seeds_over_the_gpus(tmp_path, monkeypatch):
  ttw = bench_module("time_to_walk")
  monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "3,4,5")
  calls = []

  def fake_measure(args, train_args, seed, budget, runs):  # seed s walks from 30 (s + 1) s of training
    calls.append((seed, budget))
    (runs / ttw.key(seed, budget)).mkdir(parents=True)
    walks = budget >= 30 * (seed + 1)
    return {"seed": seed, "budget_s": budget, "walks": walks, "targets_met": 4 if walks else 2,
            "training_wall_s": budget, "warmup_s": 1.0, "startup_s": 5.0, "env_steps_per_s_mean": 1.0,
            "stability": {"max_drop_after_reached": None, "approx_kl_median": 0.01},
            "cases": [{"name": c.name, "v_xy_error": 0.02, "yaw_rate_error": 0.1} for c in ttw.suite.GRID],
            "curve": {k: [0.0, 1.0] for k in ttw.CURVE_KEYS}}  # fmt: skip

  monkeypatch.setattr(ttw, "measure", fake_measure)
  fake, started = _in_process_fan_out(ttw.main)
  monkeypatch.setattr(ttw, "fan_out", fake)
  base = ["--budgets", "90", "30", "60", "--out", str(tmp_path), "--device", "cpu"]
  assert ttw.main(["--seeds", "1", "--budgets", "30", "--out", str(tmp_path), "--device", "cpu"]) == 0  # a row before
  calls.clear()
  assert ttw.main(["--seeds", "0", "1", "2", "--gpus", "all", *base]) == 0
  assert [n for n, _ in started] == ["seed0", "seed1", "seed2"]
  assert calls == [(0, 30), (1, 60), (2, 30), (2, 60), (2, 90)]  # seed 1's part resumed from its row
  table = json.loads((tmp_path / "time_to_walk.json").read_text())
  assert table["seeds"] == [
    {"seed": 0, "smallest_budget_s": 30, "measured_budgets_s": [30]},
    {"seed": 1, "smallest_budget_s": 60, "measured_budgets_s": [30, 60]},
    {"seed": 2, "smallest_budget_s": 90, "measured_budgets_s": [30, 60, 90]},
  ]
  assert (tmp_path / "runs" / "seed2_budget90").is_dir() and not (tmp_path / "parts").exists()
  assert (tmp_path / "time_to_walk.png").is_file()
  calls.clear()
  started.clear()  # everything measured: nothing is spread nor measured again
  assert ttw.main(["--seeds", "0", "1", "2", "--gpus", "all", *base]) == 0 and calls == [] and started == []
  assert ttw.main(["--seeds", "0", "1", "2", "3", "--gpus", "all", *base]) == 0  # one seed left: no spreading
  assert calls == [(3, 30), (3, 60), (3, 90)] and started == [] and not (tmp_path / "parts" / "seed3").exists()


def test_levers_spread_every_variant_and_seed_over_the_gpus(tmp_path, monkeypatch):
  levers = bench_module("levers")
  ttw = levers.time_to_walk
  monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "0,1,2,3")
  seen = []

  def fake_measure(args, train_args, seed, budget, runs):
    seen.append((tuple(train_args), seed))
    (runs / ttw.key(seed, budget)).mkdir(parents=True)
    cases = [
      {"name": c.name, "v_xy_error": 0.04, "yaw_rate_error": 0.3 if not train_args else 0.15} for c in ttw.suite.GRID
    ]
    return {"seed": seed, "budget_s": budget, "walks": False, "targets_met": 3, "iterations": 500,
            "env_steps_per_s_mean": 5.7e5, "training_wall_s": budget, "warmup_s": 1.0, "startup_s": 5.0,
            "stability": {"first_reached_s": 60.0, "max_drop_after_reached": 0.01, "approx_kl_median": 0.01},
            "cases": cases, "curve": {k: [0.0, 1.0] for k in ttw.CURVE_KEYS}}  # fmt: skip

  monkeypatch.setattr(ttw, "measure", fake_measure)
  fake, started = _in_process_fan_out(ttw.main)
  monkeypatch.setattr(levers, "fan_out", fake)
  argv = ["--variant", "base=", "--variant", "turns=--velocity.single-axis-fraction 0.3", "--seeds", "0", "1",
          "--budgets", "90", "--device", "cpu", "--gpus", "all", "--out", str(tmp_path)]  # fmt: skip
  assert levers.main(argv) == 0
  assert [n for n, _ in started] == ["base_seed0", "base_seed1", "turns_seed0", "turns_seed1"]
  assert sorted(seen) == sorted([((), 0), ((), 1), (("--velocity.single-axis-fraction", "0.3"), 0),
                                 (("--velocity.single-axis-fraction", "0.3"), 1)])  # fmt: skip
  result = json.loads((tmp_path / "levers.json").read_text())
  assert [(r["variant"], r["seed"], r["worst_yaw_rate_error"]) for r in result["rows"]] == [
    ("base", 0, 0.3), ("base", 1, 0.3), ("turns", 0, 0.15), ("turns", 1, 0.15)
  ]  # fmt: skip
  assert (tmp_path / "turns" / "runs" / "seed1_budget90").is_dir() and not (
    tmp_path / "turns" / "parts" / "seed1"
  ).exists()


def test_gpu_evidence_runs_lanes_side_by_side_one_gpu_each(tmp_path):
  """bench/gpu_evidence.sh OUT solo train / tests: two lanes at once, lane i on the i-th visible card,
  each lane's phases in order; a failed phase is named in the last step and the exit code."""
  root = pathlib.Path(__file__).parents[1]
  stub = tmp_path / "bin" / "python3"  # logs its card, its first arguments, and when it ran
  stub.parent.mkdir()
  stub.write_text('#!/bin/sh\nt0=$(date +%s.%N); sleep 0.5\n'
                  'echo "$CUDA_VISIBLE_DEVICES $t0 $(date +%s.%N) $1 $2 $3 $4" >> "$ARGV_LOG"\n'
                  'case "$*" in *solo12-flat*) [ -n "$FAIL_SOLO" ] && exit 3;; esac; exit 0\n')  # fmt: skip
  stub.chmod(0o755)
  env = {**__import__("os").environ, "PATH": f"{stub.parent}:/usr/bin:/bin", "ARGV_LOG": str(tmp_path / "argv"),
         "CUDA_VISIBLE_DEVICES": "4,6", "FAIL_SOLO": ""}  # fmt: skip
  out = tmp_path / "out"
  run = subprocess.run(["bash", "bench/gpu_evidence.sh", str(out), "solo", "train", "/", "tests"], cwd=root,
                       capture_output=True, text=True, env=env)  # fmt: skip
  assert run.returncode == 0, run.stderr
  rows = [line.split() for line in (tmp_path / "argv").read_text().splitlines()]
  by = {("solo" if "solo12-flat" in r else "tests" if "pytest" in r else "train"): r for r in rows}
  assert (by["solo"][0], by["train"][0], by["tests"][0]) == ("4", "4", "6")
  assert float(by["solo"][2]) <= float(by["train"][1])  # one lane: in order
  assert float(by["tests"][1]) < float(by["solo"][2])  # two lanes: at once
  steps = (out / "steps.txt").read_text()
  assert "solo rc=0 [lane 0, GPU 4]" in steps and "tests rc=0 [lane 1, GPU 6]" in steps
  assert steps.strip().endswith("failed: none")
  (tmp_path / "argv").unlink()
  run = subprocess.run(["bash", "bench/gpu_evidence.sh", str(out), "solo", "train", "/", "tests"], cwd=root,
                       capture_output=True, text=True, env={**env, "FAIL_SOLO": "1"})  # fmt: skip
  assert run.returncode != 0 and (out / "steps.txt").read_text().strip().endswith("failed: solo")
  assert len((tmp_path / "argv").read_text().splitlines()) == 3  # the lane goes on after a failed phase
  run = subprocess.run(["bash", "bench/gpu_evidence.sh", str(out), "solo", "/", "train", "/", "tests"], cwd=root,
                       capture_output=True, text=True, env=env)  # fmt: skip
  assert run.returncode == 2 and "3 lanes but 2 GPU(s) visible" in run.stderr


def test_the_solos_phase_tables_solo12_over_seeds_and_keeps_their_policies(tmp_path):
  """bench/gpu_evidence.sh solos: time_to_walk.py on solo12-flat, every seed at SOLO_S with its suite,
  spread over GPUS, checkpoints kept (the sim-to-sim row needs one); python3 is a stub logging argv."""
  root = pathlib.Path(__file__).parents[1]
  env = {**argv_logging_python(tmp_path), "SOLO_S": "180", "GPUS": "2"}
  run = subprocess.run(["bash", "bench/gpu_evidence.sh", str(tmp_path / "out"), "solos"], cwd=root,
                       capture_output=True, text=True, env=env)  # fmt: skip
  assert run.returncode == 0, run.stderr
  (line,) = (tmp_path / "argv").read_text().splitlines()
  assert line.startswith("bench/time_to_walk.py --task solo12-flat --seeds 0 1 2 --budgets 180 --all-budgets")
  assert "--keep-checkpoints" in line and "--gpus 2" in line and line.endswith(f"--out {tmp_path}/out/solo12_seeds")


def test_lease_plan_puts_each_chunk_in_a_call_and_extras_where_they_fit(tmp_path, monkeypatch):
  """bench/lease_plan.py: the chunks one a call in order (the job started by the last); .whl/pc and
  then each extra join the first call with room, else a call of their own before the last; what
  fits no call is one line naming the option, exit 2."""
  lease_plan = bench_module("lease_plan")
  root = tmp_path / "repo"
  (root / ".whl").mkdir(parents=True)
  (root / ".gitignore").write_text(".whl/\n")
  (root / "code.py").write_bytes(b"x" * 1000)
  subprocess.run(["git", "init", "-q"], cwd=root, check=True)
  subprocess.run(["git", "add", "."], cwd=root, check=True)
  (root / "untracked.txt").write_bytes(b"y" * 500)  # carried too: untracked but not ignored

  def folder(name, size):
    (root / ".whl" / name).mkdir()
    (root / ".whl" / name / "part-00").write_bytes(b"z" * size)

  for name, size in (("g1", 4000), ("g2", 4000), ("g10", 3000), ("pc", 300), ("kcache", 2000), ("ck", 900)):
    folder(name, size)
  tree = 1000 + 500 + len(".whl/\n")
  calls = lease_plan.plan(root, root / ".whl", [(".whl/kcache", "kc"), (".whl/ck", "ck")], 'PHASES="box"', limit=6000)
  assert [c["carry"] for c in calls] == [[".whl/g1", ".whl/pc"], [".whl/g2"], [".whl/kcache", ".whl/ck"], [".whl/g10"]]
  assert [c["bytes"] for c in calls] == [tree + 4300, tree + 4000, tree + 2900, tree + 3000]
  assert calls[0]["command"] == (
    "mkdir -p /tmp/stage && cp .whl/g1/* /tmp/stage/ && mkdir -p /tmp/stage/pc && cp .whl/pc/* /tmp/stage/pc/"
  )
  assert calls[2]["command"] == (
    "mkdir -p /tmp/stage/kc && cp .whl/kcache/* /tmp/stage/kc/ && mkdir -p /tmp/stage/ck && cp .whl/ck/* /tmp/stage/ck/"
  )
  last = calls[-1]["command"]
  assert last.startswith("cp .whl/g10/* /tmp/stage/ && bash bench/gpu_unpack.sh")
  # an extra that fits beside a chunk joins it
  calls = lease_plan.plan(root, root / ".whl", [(".whl/ck", "ck")], "", limit=7000)
  assert [c["carry"] for c in calls] == [[".whl/g1", ".whl/pc", ".whl/ck"], [".whl/g2"], [".whl/g10"]]
  assert 'cd /tmp/repo && PHASES="box" setsid nohup bash bench/lease_job.sh' in last
  # a tree grown past the room beside the first chunk: .whl/pc goes with the first chunk that has it
  (root / ".whl" / "g1" / "part-00").write_bytes(b"z" * 4400)
  calls = lease_plan.plan(root, root / ".whl", [], "", limit=tree + 4500)
  assert [c["carry"] for c in calls] == [[".whl/g1"], [".whl/g2", ".whl/pc"], [".whl/g10"]]
  assert calls[0]["command"] == "mkdir -p /tmp/stage && cp .whl/g1/* /tmp/stage/"  # a fresh machine has none
  assert calls[1]["command"] == "cp .whl/g2/* /tmp/stage/ && mkdir -p /tmp/stage/pc && cp .whl/pc/* /tmp/stage/pc/"
  with pytest.raises(ValueError, match="--whl: .whl/pc: 300 bytes"):
    lease_plan.plan(root, root / ".whl", [], "", limit=tree + 299)
  (root / ".whl" / "g1" / "part-00").write_bytes(b"z" * 4000)
  with pytest.raises(ValueError, match="--with .whl/kcache:kc"):
    lease_plan.plan(root, root / ".whl", [(".whl/kcache", "kc")], "", limit=tree + 1999)
  with pytest.raises(ValueError, match="over 5000: restage"):
    lease_plan.plan(root, root / ".whl", [], "", limit=5000)
  monkeypatch.chdir(root)
  assert lease_plan.main(["--with", ".whl/none:kc"]) == 2
  with pytest.raises(SystemExit):
    lease_plan.parse(["--with", ".whl/kcache:a/b"])


def test_suite_compare_puts_terrain_suites_side_by_side(tmp_path, capsys):
  """bench/suite_compare.py: a catwarp eval --suite JSON and a time_to_walk table's rows as columns:
  the worst falls up to the medium level, its v_xy error, signed forward error and yaw-rate error
  (from the table, else the case's), the protocol, the kick, the trials a tile and the verdict."""
  sc = bench_module("suite_compare")

  def suite(falls_l0, falls_l1, bias=None, trials=8, walks=False):
    by_kind = {"flat": {"falls": [falls_l0, falls_l1, 1.0], "v_xy_error": [0.01, 0.04, 0.5]}}
    if bias is not None:
      by_kind["flat"]["v_x_bias"] = [0.0, bias, 0.3]
      by_kind["flat"]["yaw_rate_error"] = [0.0, 0.12, 0.3]
    cases = [
      {
        "name": "flat L1",
        "v_error_mean": [-0.07, 0.0, 0.0],
        "yaw_rate_error": 0.08,
        **({"asymmetry": 0.25} if bias is not None else {}),
      },
      {"name": "push 0.6 rough", "falls_after_push": 0.125, **({"falls_before_push": 0.0} if bias is not None else {})},
      {"name": "paper protocol", "falls": 0.04},
    ]
    passed = {"medium_v_xy_error": True, "medium_falls": walks, "walks": walks}
    return {"terrain": {"medium_level": 1, "by_kind": by_kind}, "cases": cases, "passed": passed,
            "config": {"tile_trials": trials}}  # fmt: skip

  (tmp_path / "base.json").write_text(json.dumps(suite(0.0, 0.25)))
  ttw = {"suite": {"tile_trials": 32}, "rows": {"seed0_budget600": suite(0.0, 0.03, bias=-0.02, walks=True)}}
  (tmp_path / "ttw.json").write_text(json.dumps(ttw))
  out = tmp_path / "compare.md"
  assert sc.main([f"base={tmp_path}/base.json", f"lever={tmp_path}/ttw.json", "--out", str(out)]) == 0
  table = out.read_text()
  assert table == capsys.readouterr().out
  assert "| | base | lever/seed0_budget600 |" in table
  assert "| flat: worst falls L0-L1 | 25.0 % | 3.0 % |" in table  # L2's 100 % is past the medium level
  assert "| flat: L1 v_xy error | 0.040 | 0.040 |" in table
  assert "| flat: L1 v_x - v_x^des | -0.070 | -0.020 |" in table  # the case's mean, the table's bias
  assert "| flat: L1 yaw-rate error | 0.080 | 0.120 |" in table  # the case's, the table's
  assert "| flat: L1 policy asymmetry | - | 0.250 |" in table  # a suite from before it has none
  assert "| protocol falls | 4.0 % | 4.0 % |" in table and "| falls after the kick | 12.5 % | 12.5 % |" in table
  assert "| falls before the kick | - | 0.0 % |" in table  # a suite from before it has none
  assert "| trials a tile | 8 | 32 |" in table and "| walks | no | yes |" in table
  assert "| targets met | 1 of 2 | 2 of 2 |" in table
  # judged by today's five targets from their figures (the base's yaw from its case, the lever's from
  # its table): base misses the falls (25 % at L1) and the kick; lever the yaw (0.12) and the kick
  assert "| targets met, judged now | 3 of 5 | 3 of 5 |" in table
  assert "| walks on the paper's kinds alone, judged now | no (3 of 5) | no (3 of 5) |" in table  # flat is one
  (tmp_path / "flat.json").write_text(json.dumps({"rows": {"a": {"cases": []}}}))
  for bad in ([f"x={tmp_path}/flat.json"], [f"{tmp_path}/base.json"], [f"x={tmp_path}/none.json"]):
    with pytest.raises(SystemExit) as e:
      sc.main(bad)
    assert e.value.code == 2
