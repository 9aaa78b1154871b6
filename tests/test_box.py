"""g1-box on the CPU: the scene a reset makes, the scripted drop at the target, a few training
iterations."""

import json

import mujoco_warp as mjw
import numpy as np
import pytest
import torch
import warp as wp

from catwarp.cli import main
from catwarp.config import EnvConfig
from catwarp.env import Env
from catwarp.tasks import make_task
from catwarp.tasks.g1_box import G1_ARMS
from tests.helpers import bench_module


@pytest.fixture(scope="module")
def env():
  return Env(make_task("g1-box"), EnvConfig(nworld=6, device="cpu", seed=4, stagger_episodes=False))


def _yaw(q):
  return np.arctan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))


def test_a_reset_puts_the_box_between_the_hands_and_the_target_behind(env):
  env.reset()
  t, c = env.task, env.task.box_cfg
  qpos = wp.to_torch(env.d.qpos).numpy()
  mocap = env.d.mocap_pos.numpy()
  box, target, hands = t.box_pos.numpy(), t.target_pos.numpy(), t.hand_pos.numpy()
  start, goal = t.scene.start_pillar, t.scene.target_pillar
  for w in range(env.nworld):
    base, yaw = qpos[w, :3], _yaw(qpos[w, 3:7])
    # on the start pillar, its bottom on the pillar's top, between the hands (the first observation's)
    np.testing.assert_allclose(mocap[w, start, :2], box[w, :2], atol=1e-5)
    assert box[w, 2] == pytest.approx(c.pillar_height + c.size / 2, abs=1e-5)
    assert np.linalg.norm(hands[w].mean(0)[:2] - box[w, :2]) < 0.03
    inner = np.linalg.norm(hands[w, 0] - hands[w, 1]) / 2
    assert c.size / 2 < inner < c.size / 2 + 0.06  # each hand beside the box, not inside it
    # the target: on the half circle behind the robot, its centre where the box's would rest there
    off = target[w, :2] - base[:2]
    assert np.linalg.norm(off) == pytest.approx(c.target_radius, abs=1e-4)
    bearing = np.angle(np.exp(1j * (np.arctan2(off[1], off[0]) - yaw)))
    assert abs(bearing) >= np.pi / 2 - 1e-4
    np.testing.assert_allclose(mocap[w, goal, :2], target[w, :2], atol=1e-5)
    assert target[w, 2] == pytest.approx(c.pillar_height + c.size / 2, abs=1e-5)
  assert np.ptp(target[:, :2] - qpos[:, :2], axis=0).max() > 0.1  # a pillar of its own per world


def test_the_box_let_go_on_the_target_pillar_earns_the_drop_reward_without_violation(env):
  """A scripted scene: the box set on the target pillar by hand, the arms spread (q_B->T) and away
  from it. 1_B->T is on, the drop reward is at its maximum, c_B->T holds, the hands' terms are 0."""
  env.reset()
  t, io = env.task, env.io
  with env.scoped():
    qpos = wp.to_torch(env.d.qpos)
    target = torch.as_tensor(t.target_pos.numpy())
    drop = dict(G1_ARMS.drop_pose)
    for j, adr in zip(G1_ARMS.joints, t.arm_qadr.numpy()):
      qpos[:, int(adr)] = drop[j]
    a = t.scene.box_qadr
    qpos[:, a : a + 3] = target
    qpos[:, a + 3 : a + 7] = torch.tensor([1.0, 0.0, 0.0, 0.0])
    mjw.forward(env.m, env.d)  # sites, contacts and sensors of this state
    t.evaluate(io)
  m = env.view("metrics").numpy()
  cols = t.metrics_layout()
  assert np.all(m[:, cols["box_at_target"]] == 1.0)
  np.testing.assert_allclose(m[:, cols["r_drop"]].ravel(), 2.0, atol=1e-3)  # no force, the arms at q_B->T
  assert np.all(m[:, cols["r_left"]] == 0) and np.all(m[:, cols["r_right"]] == 0)  # the hands are away
  c = env.view("c").numpy()[:, t.layout["box_drop"]]
  assert np.all(c <= 0)  # letting go at the target violates nothing


def test_targets_can_be_placed_and_moved_and_long_ones_are_rescaled(env):
  """set_targets: 3 m behind every robot; the first observation's v_B->T is rescaled into the
  trained range (Fig. 5: at the start of a 3 m transport, 1.2 m). move_targets: a waypoint, with
  its pillar, and the transport's new start distance."""
  t, io, c = env.task, env.io, env.task.box_cfg
  t.set_targets(io, np.tile([3.0, np.pi], (env.nworld, 1)))
  env.reset()
  qpos = wp.to_torch(env.d.qpos).numpy()
  target, box = t.target_pos.numpy(), t.box_pos.numpy()
  np.testing.assert_allclose(np.linalg.norm(target[:, :2] - qpos[:, :2], axis=1), 3.0, atol=1e-4)
  start = t.start_distance.numpy()
  np.testing.assert_allclose(start, np.linalg.norm(target - box, axis=1), rtol=1e-5)
  seen = np.linalg.norm(env.view("obs").numpy()[:, t.obs_layout["box_to_target"]], axis=1)
  np.testing.assert_allclose(seen, c.trained_distance, atol=1e-4)  # d = d0: the top of the trained range
  t.move_targets(io, np.array([[1.0, 2.0]]), np.array([0]))
  assert np.allclose(t.target_pos.numpy()[0, :2], [1.0, 2.0]) and np.allclose(t.target_pos.numpy()[1], target[1])
  assert np.allclose(env.d.mocap_pos.numpy()[0, t.scene.target_pillar, :2], [1.0, 2.0])
  assert t.start_distance.numpy()[0] == pytest.approx(np.linalg.norm(t.target_pos.numpy()[0] - box[0]), rel=1e-5)
  t.set_targets(io, None)
  with pytest.raises(ValueError, match="set_targets needs"):
    t.set_targets(io, np.zeros((env.nworld, 2)))


def test_an_evaluation_case_sets_the_grip_friction_of_every_world(trained):
  from catwarp.tasks.box_eval import BoxCase, evaluate_box

  result = evaluate_box(str(trained), BoxCase("slippery", grip_friction=0.3), 2, 0.1, "cpu")
  assert result["grip_friction"] == pytest.approx(0.3)


def test_an_evaluation_case_has_none_of_the_trainings_far_or_moving_targets(trained, tmp_path):
  """A policy trained with --box.long-share and --box.move-share is evaluated on the case's targets:
  the nominal case's on the half circle target_radius away, staying put (the first GPU run with
  both shares drew 30 % far and 30 % moving targets into its 'nominal' case)."""
  from catwarp.tasks.box_eval import BoxCase, evaluate_box

  ckpt = torch.load(trained / "model.pt", weights_only=False)
  ckpt["config"]["box"].update(long_share=1.0, move_share=1.0, variety_from=0.5)
  torch.save(ckpt, tmp_path / "model.pt")
  result = evaluate_box(str(tmp_path), BoxCase("nominal"), 8, 0.1, "cpu")
  start = np.array([[w[0] for w in result["paths"]], [t[0] for t in result["targets"]]], float)
  radius = np.linalg.norm(start[1] - start[0], axis=1)
  np.testing.assert_allclose(radius, ckpt["config"]["box"]["target_radius"], atol=0.05)  # 1.0: in [0.83, 3] m
  assert all(len({tuple(t) for t in leg}) == 1 for leg in result["targets"])  # none moved


def test_a_moving_target_moves_on_when_the_box_comes_near(env):
  """--box.move-share's targets in the env: with a move left, the box set 0.2 m short of the target
  moves it on (and its pillar) in the step's evaluation, before the rewards read it; d0 and the
  carry reward follow the new leg."""
  env.reset()
  t, io = env.task, env.io
  old = t.target_pos.numpy().copy()
  with env.scoped():
    t.moves_left.fill_(1)
    qpos = wp.to_torch(env.d.qpos)
    a = t.scene.box_qadr
    short = torch.as_tensor(old[:, :2]) - torch.tensor([0.2, 0.0])
    qpos[:, a : a + 2] = short
    mjw.forward(env.m, env.d)
    t.evaluate(io)
  new, box = t.target_pos.numpy(), t.box_pos.numpy()
  assert np.all(t.moves_left.numpy() == 0)
  away = np.linalg.norm(new[:, :2] - box[:, :2], axis=1)
  assert np.all(away >= t.box_cfg.target_radius - 1e-4) and np.all(away <= t.box_cfg.long_radius + 1e-4)
  np.testing.assert_allclose(env.d.mocap_pos.numpy()[:, t.scene.target_pillar, :2], new[:, :2], atol=1e-5)
  np.testing.assert_allclose(t.start_distance.numpy(), np.linalg.norm(new - box, axis=1), rtol=1e-5)
  # r_T of the new leg, its start seen at min(d0, 1.2 m)
  r_carry = env.view("metrics").numpy()[:, t.metrics_layout()["r_carry"]].ravel()
  np.testing.assert_allclose(r_carry, t.box_cfg.carry_offset - np.minimum(away, 1.2), atol=0.02)
  env.reset()


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
  out = tmp_path_factory.mktemp("box")
  args = ["train", "g1-box", "--env.nworld", "4", "--env.device", "cpu", "--ppo.horizon", "4", "--ppo.minibatch-size", "8",
          "--ppo.epochs", "1", "--ppo.actor-hidden", "32", "--ppo.critic-hidden", "32", "--run.max-iterations", "3",
          "--run.no-console", "--run.log-dir", str(out), "--run.run-name", "box"]  # fmt: skip
  assert main(args) == 0
  return out / "box"


def test_g1_box_trains_a_few_iterations_on_the_cpu(trained):
  payload = torch.load(trained / "model.pt", weights_only=False)
  assert payload["task"] == "g1-box" and payload["num_actions"] == 16 and len(payload["history"]) == 3
  row = payload["history"][-1]
  assert {"box_at_target", "r_carry", "r_drop", "violation/box_drop"} <= set(row)
  assert np.isfinite([row["reward"], row["r_carry"]]).all()


def test_a_finished_run_of_the_old_bool_resumes_under_another_exploration_setting(trained, tmp_path, capsys):
  """A run trained with --box.no-explore-at-target (a bool in its config, before the three values)
  goes on with `--run.resume RUN --box.explore-at-target max`: the resumed run trains under max, its
  history and provenance continue, and the notice names the override."""
  from catwarp.checkpoints import save_checkpoint

  payload = torch.load(trained / "model.pt", weights_only=False)
  payload["config"]["box"]["explore_at_target"] = False  # what such a run stored
  payload["config"]["box"]["mass"] = 1.5  # and a setting of its own, not a new run's default
  src = tmp_path / "old" / "model.pt"
  save_checkpoint(src, payload)
  args = ["train", "--run.resume", str(src), "--run.max-iterations", "4", "--box.explore-at-target", "max",
          "--run.log-dir", str(tmp_path), "--run.run-name", "ft"]  # fmt: skip
  assert main(args) == 0
  err = capsys.readouterr().err
  assert f"resuming {src} at iteration 3 with its own settings; overridden: --box.explore-at-target 'max'" in err
  after = torch.load(tmp_path / "ft" / "model.pt", weights_only=False)
  assert after["config"]["box"]["explore_at_target"] == "max" and after["iteration"] == 4
  assert [h["iteration"] for h in after["history"]] == [1, 2, 3, 4]
  assert [(p["from_iteration"], p["to_iteration"]) for p in after["provenance"]] == [(0, 3), (3, 4)]
  # the rest of the box section is the run's own, not the defaults of a new run
  assert after["config"]["box"]["mass"] == 1.5
  assert {k: v for k, v in after["config"]["box"].items() if k != "explore_at_target"} == {
    k: v for k, v in payload["config"]["box"].items() if k != "explore_at_target"
  }


def test_eval_takes_a_target_distance_and_waypoints(trained, tmp_path, capsys):
  import json

  out = tmp_path / "wp.json"
  args = ["eval", "--checkpoint", str(trained), "--trials", "3", "--duration-s", "0.6", "--device", "cpu",
          "--waypoints", "0.3", "0.0", "-1.0", "0.5", "--output", str(out), "--record", str(tmp_path / "wp.npz"),
          "--record-worlds", "2", "--grip-friction", "0.6"]  # fmt: skip
  assert main(args) == 0
  printed = capsys.readouterr().out
  assert '"success_rate"' in printed and '"trace"' not in printed and '"paths"' not in printed  # the file has them
  result = json.loads(out.read_text())
  assert result["grip_friction"] == pytest.approx(0.6) and "trace" in result
  assert result["name"] == "waypoints" and result["trials"] == 3 and result["waypoints"] == [[0.3, 0.0], [-1.0, 0.5]]
  assert result["switch_radius"] == pytest.approx(0.4)  # the task's --box.switch-radius
  assert 0 <= result["success_rate"] <= 1 and 0 <= result["falls"] <= 1 and 0 <= result["box_drops"] <= 1
  assert result["success_rate"] + result["falls"] + result["box_drops"] + result["held_at_end"] <= 1 + 1e-9
  paths = np.asarray(result["paths"])
  assert result["trace_dt_s"] == pytest.approx(0.1)
  assert paths.shape == (3, 6, 2) and np.isfinite(paths).all()  # the first worlds' base xy every 0.1 s
  trace = {k: np.asarray(v, dtype=float) for k, v in result["trace"].items()}  # None (NaN) after a trial's end
  assert all(v.shape == (3, 6) for v in trace.values())
  alive = np.isfinite(trace["box_height"])
  assert alive[:, 0].all() and all(np.array_equal(np.isfinite(v), alive) for v in trace.values())
  assert np.all(trace["box_height"][alive] > 0.6) and np.all(trace["base_speed"][alive] >= 0)  # 0.6 s: still held
  # the second waypoint is 1.36 m from the box, past the trained 1.2 m: its start is seen at 1.2 (Fig. 5)
  assert np.all(trace["distance"][:, 0] > 1.3)
  np.testing.assert_allclose(trace["seen_distance"][:, 0], 1.2, atol=0.03)
  # the box starts 0.26 m in front of the base, within 0.4 m of the first waypoint: the target moves
  # on to the second at once, |(-1.0, 0.5)| = 1.118 m from where the robot started
  reach = np.linalg.norm(np.asarray(result["targets"])[:, -1] - paths[:, 0], axis=1)
  np.testing.assert_allclose(reach, np.hypot(-1.0, 0.5), atol=0.1)
  # the recording (for `catwarp view --replay`) shows the target pillar where the waypoint put it
  from catwarp.recording import Recording

  rec = Recording.load(tmp_path / "wp.npz")
  pillar = rec.geometry.body_names.index("target_pillar")
  assert rec.nworld == 2 and rec.steps == 31  # the reset state and 30 steps
  np.testing.assert_allclose(rec.xpos[-1, :, pillar, :2], np.asarray(result["targets"])[:2, -1], atol=6e-4)  # 1 mm JSON
  capsys.readouterr()
  assert main(["eval", "--checkpoint", str(trained), "--target-distance", "-1", "--device", "cpu"]) == 2
  assert "--target-distance must be a finite distance > 0 m, got -1.0" in capsys.readouterr().err
  assert main(["eval", "--checkpoint", str(trained), "--waypoints", "1", "--device", "cpu"]) == 2
  assert "--waypoints must be finite x y pairs" in capsys.readouterr().err
  assert main(["eval", "--checkpoint", str(trained), "--grip-friction", "0", "--device", "cpu"]) == 2
  assert "--grip-friction must be a finite friction > 0, got 0.0" in capsys.readouterr().err


def test_eval_of_a_box_policy_takes_task_options(trained, tmp_path, capsys):
  """--task-options on a box checkpoint: g1-box options on top of the case. Fig. 5's parameters
  set so that a 3 m transport is seen 0.6 m away until it is (a cap, not a compression); an
  unknown option or --task is one line naming it."""
  import json

  out = tmp_path / "cap.json"
  cap = "--box.keep-near 0.6 --box.keep-far 0.005 --box.trained-distance 0.606"
  args = ["eval", "--checkpoint", str(trained), "--trials", "2", "--duration-s", "0.2", "--device", "cpu",
          "--target-distance", "3", f"--task-options={cap}", "--output", str(out)]  # fmt: skip
  assert main(args) == 0
  result = json.loads(out.read_text())
  assert result["seen_mapping"] == {"trained_distance": 0.606, "keep_near": 0.6, "keep_far": 0.005}
  assert result["switch_radius"] is None  # no waypoints
  trace = result["trace"]
  assert np.all(np.asarray(trace["distance"], dtype=float)[:, 0] > 2.9)
  np.testing.assert_allclose(np.asarray(trace["seen_distance"], dtype=float), 0.6, atol=0.01)
  capsys.readouterr()
  bad = ["eval", "--checkpoint", str(trained), "--device", "cpu"]
  assert main([*bad, "--task-options=--box.bogus 1"]) == 2
  assert "--task-options '--box.bogus 1': " in capsys.readouterr().err
  assert main([*bad, "--task", "g1-flat"]) == 2
  assert "--task evaluates a velocity policy on another task, not a box transport checkpoint" in capsys.readouterr().err


def test_a_box_policy_exports_and_plays_a_trial_in_mujoco_c(trained, tmp_path, capsys):
  """catwarp export of a g1-box run, then catwarp play: a box trial in MuJoCo C, judged (success,
  fall, drop), with its own options checked."""
  import json

  assert main(["export", "--checkpoint", str(trained), "--out", str(tmp_path)]) == 0
  capsys.readouterr()
  side = json.loads((tmp_path / "policy.json").read_text())
  assert side["task"] == "g1-box" and side["commands"] is None and side["actions"]["size"] == 16
  assert [b["name"] for b in side["observation"]["blocks"]][-5:] == ["box_to_target", "left_hand_to_box",
                                                                     "right_hand_to_box", "heading_to_box", "heading_to_target"]  # fmt: skip
  play = ["play", "--policy", str(tmp_path / "policy.onnx"), "--seconds", "0.6"]
  assert main([*play, "--target-distance", "3.0", "--target-bearing", "2.5"]) == 0
  out = json.loads(capsys.readouterr().out)
  x, y = out["target"][:2]  # the robot starts at the origin facing +x
  assert np.hypot(x, y) == pytest.approx(3.0) and np.arctan2(y, x) == pytest.approx(2.5)
  assert {"success", "fell", "dropped", "final_box_to_target"} <= set(out) and out["simulated_s"] <= 0.6 + 1e-9
  assert main([*play, "--target-distance", "0"]) == 2
  assert "--target-distance must be a finite number > 0 m" in capsys.readouterr().err
  assert main([*play, "--push", "0.5"]) == 2
  assert "--push is for velocity-tracking policies" in capsys.readouterr().err


@pytest.mark.slow
def test_train_eval_trains_g1_box_and_runs_its_evaluation(tmp_path):
  """bench/train_eval.py --task g1-box: training, then bench/box_eval.py's cases (each box size a
  model of its own), the curves and the top-down paths."""
  import json
  import pathlib
  import subprocess
  import sys

  script = pathlib.Path(__file__).parents[1] / "bench/train_eval.py"
  args = ["--task", "g1-box", "--nworld", "4", "--max-time-s", "2", "--trials", "2", "--suite-trials", "2",
          "--suite-duration-s", "0.3", "--device", "cpu", "--out", str(tmp_path), "--ppo.horizon", "4",
          "--ppo.minibatch-size", "8", "--ppo.epochs", "1", "--ppo.actor-hidden", "32", "--ppo.critic-hidden", "32",
          "--run.no-console"]  # fmt: skip
  proc = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True)
  assert proc.returncode == 0, proc.stderr[-2000:]
  summary = json.loads((tmp_path / "summary.json").read_text())
  cases = summary["box_eval"]["cases"]
  assert summary["task"] == "g1-box" and summary["box_eval"]["device"] == "cpu"
  assert [c["name"] for c in cases] == ["nominal", *(f"size {s:.2f} m" for s in (0.11, 0.15, 0.19, 0.22, 0.24)),
                                        "grip friction 0.5", "long 3 m", "waypoints"]  # fmt: skip
  assert [c["box_size"] for c in cases[:7]] == pytest.approx([0.19, 0.11, 0.15, 0.19, 0.22, 0.24, 0.19])
  assert cases[7]["target_distance"] == 3.0 and len(cases[8]["waypoints"]) == 3
  assert set(summary["passed"]) == {"nominal_success", "train_time"} and summary["stability"]["collapsed"] in (
    True,
    False,
  )
  for png in ("curve.png", "box_paths.png", "box_trace.png"):
    assert (tmp_path / png).stat().st_size > 1000


def test_sim2sim_box_runs_the_same_targets_in_both_simulators(trained, tmp_path):
  """bench/sim2sim_box.py: the exported policy's trials at evenly spread bearings of the half circle,
  one MuJoCo-Warp world each and one after the other in MuJoCo C, every outcome in the JSON."""
  import json
  import pathlib
  import sys

  sys.path.insert(0, str(pathlib.Path(__file__).parents[1] / "bench"))
  import sim2sim_box

  assert sim2sim_box.bearings(2) == pytest.approx([3 * np.pi / 4, 5 * np.pi / 4])
  args = ["--checkpoint", str(trained), "--bearings", "2", "--seconds", "0.3", "--variants", "as-trained", "1ms",
          "--out", str(tmp_path)]  # fmt: skip
  assert sim2sim_box.main(args) == 0
  result = json.loads((tmp_path / "sim2sim_box.json").read_text())
  assert [r["name"] for r in result["rows"]] == ["MuJoCo-Warp", "MuJoCo C, as-trained", "MuJoCo C, 1ms"]
  for row in result["rows"]:
    assert row["trials"] == 2 and [o["bearing"] for o in row["outcomes"]] == pytest.approx(result["bearings"])
    assert row["successes"] + row["falls"] + row["drops"] <= 2  # 0.3 s: a trial may also just run out
    assert row["successes"] == sum(o["success"] for o in row["outcomes"])


def test_a_case_puts_each_worlds_target_at_its_bearing(trained):
  """BoxCase.bearings: world i's target at the (i mod k)-th bearing from its robot's heading, at the
  trained radius; per_world gives every trial's outcome."""
  from catwarp.evaluate import env_and_policy_from_checkpoint
  from catwarp.tasks.box_eval import BoxCase, run_case

  env, policy = env_and_policy_from_checkpoint(str(trained), 3, "cpu", 1, episode_length_s=1.0)
  result = run_case(env, policy, BoxCase("b", bearings=(2.0, 4.0)), 0.1, record=3, per_world=True)
  out = result["per_world"]
  assert (
    set(out) == {"success_s", "fell", "dropped", "held", "closest_m", "kept", "placed_m", "after_speed_mps"}
    and len(out["fell"]) == 3
  )
  # held: the trial goes on, without a success, and the hands press the box at the last step
  force = env.task.hand_force.numpy().sum(1)
  ended = np.array(out["fell"]) | np.array(out["dropped"])
  want = ~ended & np.array([x is None for x in out["success_s"]]) & (force >= env.task.box_cfg.drop_force_lim)
  assert out["held"] == want.tolist() and result["held_at_end"] == pytest.approx(want.mean())
  closest, first = np.array(out["closest_m"], float), np.asarray(result["trace"]["distance"], float)[:, 0]
  assert np.all(closest <= first + 1e-3) and np.all(closest > 0.3)  # 0.1 s of a 1 m way
  assert result["closest_median_m"] == pytest.approx(np.median(closest), abs=1e-4)
  assert result["grip_friction"] == env.task.box_cfg.friction  # as trained: --box.friction
  radius = env.task.box_cfg.target_radius
  # the reset's polar targets (distance, bearing from each heading: the reset kernel's test places them)
  np.testing.assert_allclose(env.task.target_polar.numpy(), [[radius, 2.0], [radius, 4.0], [radius, 2.0]], rtol=1e-6)
  targets = np.asarray(result["targets"], dtype=float)[:, 0]  # (3, 2) after 0.1 s: the targets have not moved
  start = np.asarray(result["paths"], dtype=float)[:, 0]
  np.testing.assert_allclose(np.linalg.norm(targets - start, axis=1), radius, atol=0.03)


def test_a_trial_that_keeps_pressing_the_box_counts_as_held(env):
  """held_at_end: a scripted policy that closes both shoulder rolls as far as the actions reach
  presses the box in some worlds by 0.3 s; each trial is held exactly where it goes on, has no
  success and its hands press the box at the last step."""
  from catwarp.tasks.box_eval import BoxCase, run_case

  t = env.task
  joints = list(t.joints)
  left, right = joints.index("left_shoulder_roll_joint"), joints.index("right_shoulder_roll_joint")

  class Squeeze:
    def mu(self, obs):
      a = torch.zeros(obs.shape[0], t.num_actions)
      a[:, left], a[:, right] = -t.action_clip, t.action_clip
      return a

  result = run_case(env, Squeeze(), BoxCase("squeeze"), 0.3, record=1, per_world=True)
  out, force = result["per_world"], t.hand_force.numpy().sum(1)
  ended = np.array(out["fell"]) | np.array(out["dropped"])
  want = ~ended & np.array([x is None for x in out["success_s"]]) & (force >= t.box_cfg.drop_force_lim)
  assert want.any() and out["held"] == want.tolist()
  assert result["held_at_end"] == pytest.approx(want.mean())
  env.reset()


def test_after_a_success_the_box_is_kept_and_the_robots_speed_measured(env):
  """kept_on_target, placed_median_m and after_success_speed_mps: a scripted policy sets world w's
  box on its target pillar 1 cm x w off its centre at the first step (the hands away: a success once
  it rests) and holds the stand pose; at the 10th it moves world 0's box 0.3 m aside. Every trial
  succeeds with its box where it was set, all but world 0's box stay, and each trial's after-success
  speed is the mean of the base's speed over the steps after its success (read here, before each
  step and after the last)."""
  from catwarp.tasks.box_eval import BoxCase, run_case

  t = env.task
  a = t.scene.box_qadr
  speeds = []
  offsets = np.zeros((env.nworld, 3), np.float32)
  offsets[:, 0] = 0.01 * np.arange(env.nworld)  # 0-5 cm off the centre, inside the 7.5 cm zone

  class Place:
    calls = 0

    def mu(self, obs):
      with env.scoped():
        qpos, qvel = wp.to_torch(env.d.qpos), wp.to_torch(env.d.qvel)
        if self.calls > 0:
          speeds.append(torch.linalg.vector_norm(qvel[:, :2], dim=1).numpy().copy())
        if self.calls == 0:
          qpos[:, a : a + 3] = torch.as_tensor(t.target_pos.numpy() + offsets)
          qpos[:, a + 3 : a + 7] = torch.tensor([1.0, 0.0, 0.0, 0.0])
        if self.calls == 10:
          qpos[0, a + 1] += 0.3
      self.calls += 1
      return torch.zeros(obs.shape[0], t.num_actions)

  result = run_case(env, Place(), BoxCase("placed"), 0.5, record=1, per_world=True)
  speeds.append(torch.linalg.vector_norm(wp.to_torch(env.d.qvel)[:, :2], dim=1).numpy().copy())
  out, speeds = result["per_world"], np.stack(speeds)  # (steps, nworld): after each step
  assert all(s is not None for s in out["success_s"]) and result["success_rate"] == 1.0
  assert out["kept"] == [False] + [True] * (env.nworld - 1)
  np.testing.assert_allclose(out["placed_m"], offsets[:, 0], atol=3e-3)  # where it was set, as it settled
  assert result["placed_median_m"] == pytest.approx(np.median(out["placed_m"]), abs=1e-4)
  assert result["kept_on_target"] == pytest.approx((env.nworld - 1) / env.nworld)
  for w in range(env.nworld):
    k = round(out["success_s"][w] / env.policy_dt)  # the steps up to and with the success
    assert out["after_speed_mps"][w] == pytest.approx(speeds[k:, w].mean(), abs=1e-4)
  assert result["after_success_speed_mps"] == pytest.approx(np.median(out["after_speed_mps"]), abs=1e-4)
  env.reset()


def test_grip_friction_is_the_boxs_and_drawn_per_world(capsys):
  """--box.grip-friction: each world's box collider gets its own sliding friction from the range
  (geom_friction batched per world), the rest of the model as built; the box's collider has
  priority, so its contacts (the grip) take its friction. A bad range is one line naming it."""
  from catwarp.tasks.box import BoxConfig

  task = make_task("g1-box", box=BoxConfig(grip_friction=(0.4, 0.6)))
  env = Env(task, EnvConfig(nworld=5, device="cpu", seed=2))
  mjm = env.io.mjm
  box = mjm.geom("box_geom").id
  assert mjm.geom_priority[box] > mjm.geom_priority[np.arange(mjm.ngeom) != box].max()
  friction = env.m.geom_friction.numpy()
  assert friction.shape == (5, mjm.ngeom, 3)
  grip = friction[:, box, 0]
  np.testing.assert_allclose(grip, task.grip_friction, rtol=1e-6)
  assert np.all((grip >= 0.4) & (grip <= 0.6)) and np.ptp(grip) > 0.02  # a friction of its own per world
  others = np.ones(mjm.ngeom, bool)
  others[box] = False
  np.testing.assert_allclose(friction[:, others], np.broadcast_to(mjm.geom_friction[others], (5, others.sum(), 3)))
  np.testing.assert_allclose(friction[:, box, 1:], np.broadcast_to(mjm.geom_friction[box, 1:], (5, 2)))
  for bad in ("0.5 0.2", "0 1"):
    assert main(["train", "g1-box", "--box.grip-friction", *bad.split(), "--env.device", "cpu"]) == 2
    assert "--box.grip-friction must be (0, 0) or (lo, hi) with 0 < lo <= hi" in capsys.readouterr().err


def test_box_options_of_eval_refuse_a_velocity_policy(capsys):
  import pathlib

  walker = str(pathlib.Path(__file__).parent / "data/g1_flat_walking/model.pt")
  for extra in (["--grip-friction", "0.5"], ["--target-distance", "2"]):
    assert main(["eval", "--checkpoint", walker, *extra, "--device", "cpu"]) == 2
    assert (
      "--target-distance, --waypoints and --grip-friction are for a box transport checkpoint" in capsys.readouterr().err
    )


def test_box_size_is_drawn_per_world_and_the_collision_sees_it(capsys):
  """--box.size-range: each world's box collider gets its own side (geom_size, its bounding sphere
  and box batched per world), the body the inertia of a solid cube of --box.mass, and a reset rests
  it on its pillar by that side. Stepped with the holding pose for 0.2 s, each box stays where it
  was put and touches its pillar without sinking into it: the contacts use that world's side (the
  built 0.19 m would sink it 2-3.5 cm into the pillar). A bad range is one line naming it."""
  from catwarp.tasks.box import BoxConfig

  task = make_task("g1-box", box=BoxConfig(size_range=(0.12, 0.15)))
  env = Env(task, EnvConfig(nworld=4, device="cpu", seed=3, stagger_episodes=False))
  mjm, c, m = env.io.mjm, task.box_cfg, env.m
  g, b = mjm.geom("box_geom").id, mjm.body("box").id
  side = task.box_size
  half = np.tile(side[:, None] / 2, (1, 3))
  assert np.all((side >= 0.12) & (side <= 0.15)) and np.ptp(side) > 0.005
  np.testing.assert_allclose(m.geom_size.numpy()[:, g], half, rtol=1e-6)
  np.testing.assert_allclose(m.geom_rbound.numpy()[:, g], np.sqrt(3) * side / 2, rtol=1e-6)
  np.testing.assert_allclose(m.geom_aabb.numpy()[:, g], np.stack([np.zeros_like(half), half], 1), rtol=1e-6)
  np.testing.assert_allclose(m.body_inertia.numpy()[:, b], c.mass * half**2 * 4 / 6, rtol=1e-5)
  other = np.arange(mjm.ngeom) != g
  np.testing.assert_allclose(m.geom_size.numpy()[:, other], np.broadcast_to(mjm.geom_size[other], (4, other.sum(), 3)))
  env.reset()
  rest = c.pillar_height + side / 2
  np.testing.assert_allclose(task.box_pos.numpy()[:, 2], rest, atol=1e-5)
  np.testing.assert_allclose(task.target_pos.numpy()[:, 2], rest, atol=1e-5)
  for _ in range(10):
    env.step(torch.zeros(env.nworld, task.num_actions))
  np.testing.assert_allclose(task.box_pos.numpy()[:, 2], rest, atol=4e-3)
  n = int(env.d.nacon.numpy()[0])
  pair, dist, world = env.d.contact.geom.numpy()[:n], env.d.contact.dist.numpy()[:n], env.d.contact.worldid.numpy()[:n]
  on_pillar = np.all(np.sort(pair, axis=1) == sorted((g, mjm.geom("start_pillar_geom").id)), axis=1)
  assert set(world[on_pillar]) == set(range(env.nworld))
  assert dist[on_pillar].min() > -8e-3  # the built side: -2 to -3.5 cm
  for bad in ("0.2 0.1", "0 0.1", "0.1 0.5"):
    assert main(["train", "g1-box", "--box.size-range", *bad.split(), "--env.device", "cpu"]) == 2
    msg = "--box.size-range must be (0, 0) or (lo, hi) with 0 < lo <= hi < pillar_side + 0.2 m"
    assert msg in capsys.readouterr().err


def test_the_variety_waits_for_its_share_of_the_budget(capsys):
  """--box.variety-from 0.5: before it the paper's task in every world (the built box and friction,
  every target 0.83 m away and staying put); from it on, at each world's next reset, its drawn side
  and grip friction in the model, its box resting by its own side, and far and moving targets. A
  world in its episode keeps the box it holds."""
  from catwarp.tasks.box import BoxConfig

  box = BoxConfig(long_share=1.0, move_share=1.0, size_range=(0.12, 0.15), grip_friction=(0.3, 0.4), variety_from=0.5)
  task = make_task("g1-box", box=box)
  env = Env(task, EnvConfig(nworld=4, device="cpu", seed=3, stagger_episodes=False))
  mjm, m, io = env.io.mjm, env.m, env.io
  g = mjm.geom("box_geom").id

  def targets():
    env.reset()
    base = wp.to_torch(env.d.qpos)[:, :2].numpy()
    return np.linalg.norm(task.target_pos.numpy()[:, :2] - base, axis=1), task.moves_left.numpy()

  env.set_progress(0.4)
  np.testing.assert_allclose(m.geom_size.numpy()[:, g], 0.095, rtol=1e-6)
  np.testing.assert_allclose(m.geom_friction.numpy()[:, g, 0], 1.0)
  radius, moves = targets()
  np.testing.assert_allclose(radius, 0.83, atol=1e-4)
  assert np.all(moves == 0) and task.grip_friction is None
  np.testing.assert_allclose(task.box_pos.numpy()[:, 2], 0.675 + 0.095, atol=1e-5)
  env.set_progress(0.5)
  assert "--box.variety-from 0.5 reached" in capsys.readouterr().err
  side = np.random.default_rng(io.seed + 27183).uniform(0.12, 0.15, 4)  # the draw at the start would be
  np.testing.assert_allclose(task.box_size, side, rtol=1e-6)
  grip = task.grip_friction
  assert np.all((grip >= 0.3) & (grip <= 0.4)) and np.ptp(grip) > 0.005
  # the worlds in their episodes keep the box they hold; a reset world gets its own (worlds 0 and 2)
  np.testing.assert_allclose(m.geom_size.numpy()[:, g], 0.095, rtol=1e-6)
  np.testing.assert_allclose(m.geom_friction.numpy()[:, g, 0], 1.0)
  task.reset(io, wp.array([1, 0, 1, 0], dtype=int, device="cpu"))
  half = np.where([True, False, True, False], side / 2, 0.095)
  np.testing.assert_allclose(m.geom_size.numpy()[:, g], np.tile(half[:, None], (1, 3)), rtol=1e-6)
  np.testing.assert_allclose(m.geom_friction.numpy()[:, g, 0], np.where([True, False, True, False], grip, 1.0))
  np.testing.assert_allclose(task.box_half.numpy(), half, rtol=1e-6)
  radius, moves = targets()
  np.testing.assert_allclose(m.geom_size.numpy()[:, g], np.tile(side[:, None] / 2, (1, 3)), rtol=1e-6)
  np.testing.assert_allclose(m.geom_friction.numpy()[:, g, 0], grip, rtol=1e-6)
  assert np.all(radius > 0.84) and np.all(radius <= 3.0 + 1e-4) and np.all(moves == box.moves)
  np.testing.assert_allclose(task.box_pos.numpy()[:, 2], 0.675 + side / 2, atol=1e-5)
  env.set_progress(0.6)
  assert "reached" not in capsys.readouterr().err  # once
  for bad, msg in ((["--box.variety-from", "0.3"], "--box.variety-from gates nothing"),
                   (["--box.long-share", "0.3", "--box.variety-from", "1"], "--box.variety-from must be a share")):  # fmt: skip
    assert main(["train", "g1-box", *bad, "--env.device", "cpu"]) == 2
    assert msg in capsys.readouterr().err


def test_the_variety_waits_for_the_box_at_the_target_and_a_resume_keeps_it(capsys):
  """--box.variety-at-target 0.5: the variety applies at the first iteration that finds half of the
  worlds' boxes at the target (their 1_B->T metrics column), whatever the progress; the checkpoint's
  curriculum state brings it back on the fresh worlds of a resume, an old checkpoint's (none saved)
  leaves the gate waiting, and a resume's state.pt brings it back through the device gate."""
  from catwarp.tasks.box import BoxConfig

  box = BoxConfig(long_share=1.0, variety_at_target=0.5)
  task = make_task("g1-box", box=box)
  env = Env(task, EnvConfig(nworld=4, device="cpu", seed=3, stagger_episodes=False))
  col = task.terms.box_at_target

  def at_target(*flags):
    metrics = env.io.metrics.numpy().copy()
    metrics[:, col] = flags
    env.io.metrics.assign(metrics)

  def radii():
    env.reset()
    base = wp.to_torch(env.d.qpos)[:, :2].numpy()
    return np.linalg.norm(task.target_pos.numpy()[:, :2] - base, axis=1)

  assert task.curriculum_state(env.io)["variety_applied"].tolist() == [0]
  at_target(1, 0, 0, 0)
  env.set_progress(0.9)
  assert not task.variety_applied and task.variety_on.numpy().tolist() == [0]
  np.testing.assert_allclose(radii(), 0.83, atol=1e-4)
  at_target(1, 1, 0, 0)
  env.set_progress(0.1)
  assert task.variety_applied and task.variety_on.numpy().tolist() == [1]
  assert "--box.variety-at-target 0.5 (box at the target in 0.500 of the worlds) reached" in capsys.readouterr().err
  assert np.all(radii() > 0.84)
  state = task.curriculum_state(env.io)
  assert state["variety_applied"].tolist() == [1]

  fresh = make_task("g1-box", box=box)
  fresh_env = Env(fresh, EnvConfig(nworld=2, device="cpu", seed=5, stagger_episodes=False))
  assert fresh.restore_curriculum_state(fresh_env.io, {}) == "the variety's gate not reached yet"
  assert not fresh.variety_applied and fresh.variety_on.numpy().tolist() == [0]
  assert fresh.restore_curriculum_state(fresh_env.io, state) == "the variety on"
  assert fresh.variety_applied and fresh.variety_on.numpy().tolist() == [1]
  # a resume with state.pt writes the device gate back (Env.load_state_dict), not the flag: the next
  # iteration takes the gate as it finds it, whatever the share at the target
  env.load_state_dict({**env.state_dict(), "task.variety_on": np.array([1], np.int32)})
  task.variety_applied = False
  at_target(0, 0, 0, 0)
  env.set_progress(0.1)
  assert task.variety_applied and "reached" not in capsys.readouterr().err
  for bad, msg in ((["--box.variety-at-target", "0.3"], "--box.variety-at-target gates nothing"),
                   (["--box.long-share", "0.3", "--box.variety-at-target", "1"],
                    "--box.variety-at-target must be a share of the worlds in [0, 1)")):  # fmt: skip
    assert main(["train", "g1-box", *bad, "--env.device", "cpu"]) == 2
    assert msg in capsys.readouterr().err


def test_a_release_grace_is_counted_in_control_steps(capsys):
  """--box.release-grace 0.1 s is 5 control steps at 50 Hz, held by the constraint kernel's params;
  a negative grace is one line naming it."""
  from catwarp.tasks.box import BoxConfig

  env = Env(make_task("g1-box", box=BoxConfig(release_grace=0.1)), EnvConfig(nworld=2, device="cpu"))
  assert env.policy_dt == pytest.approx(0.02) and env.task.box_params.grace_steps == 5
  assert main(["train", "g1-box", "--box.release-grace", "-1", "--env.device", "cpu"]) == 2
  assert "--box.release-grace must be >= 0" in capsys.readouterr().err


def test_the_still_base_reward_reaches_the_kernel_and_is_off_by_default(capsys):
  """--box.w-stand and --box.stand-scale land in the reward kernel's weights and params (0 by
  default: Table III's reward); the metric r_stand is logged either way; bad values are one line
  naming the option."""
  from catwarp.tasks.box import BoxConfig

  assert BoxConfig().w_stand == 0.0
  task = Env(make_task("g1-box", box=BoxConfig(w_stand=0.5, stand_scale=0.3)), EnvConfig(nworld=2, device="cpu")).task
  assert task.box_weights.stand == 0.5 and task.box_params.stand_scale == pytest.approx(0.3)
  assert "r_stand" in [m.name for m in task.metrics]
  for bad, msg in ((["--box.w-stand", "-1"], "--box.w-stand must be >= 0"),
                   (["--box.stand-scale", "0"], "--box.stand-scale must be > 0")):  # fmt: skip
    assert main(["train", "g1-box", *bad, "--env.device", "cpu"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert msg in line, line


def test_exploration_at_the_target_takes_three_values_and_reads_old_configs(capsys):
  """--box.explore-at-target paper/off/max are the reward kernel's codes 0/1/2; a checkpoint's config
  from before the three values stored a bool (true: paper, false: off)."""
  from catwarp.tasks import task_entry
  from catwarp.tasks.box import BoxConfig

  for value, code in (("paper", 0), ("off", 1), ("max", 2)):
    env = Env(make_task("g1-box", box=BoxConfig(explore_at_target=value)), EnvConfig(nworld=1, device="cpu"))
    assert env.task.box_params.explore_at_target == code
  entry = task_entry("g1-box")
  for stored, value in ((True, "paper"), (False, "off")):
    assert entry.config_from_dict({"box": {"explore_at_target": stored}}).box.explore_at_target == value
  assert main(["train", "g1-box", "--box.explore-at-target", "sometimes", "--env.device", "cpu"]) == 2
  assert "--box.explore-at-target must be one of paper, off, max, got 'sometimes'" in capsys.readouterr().err


def test_box_terms_bands_the_terms_by_the_distance_to_the_target():
  """bench/box_terms.py's bands against numpy on hand-made steps: world-steps after a world's end
  are left out, a band with none has no means."""
  band_rows = bench_module("box_terms").band_rows
  distance = np.array([[0.05, 0.1, 0.2, 0.7], [0.04, 0.12, 0.5, 0.9]])
  alive = np.array([[True, True, True, True], [True, True, True, False]])
  explore = np.array([[1.0, 0.9, 0.8, 0.2], [0.5, 0.7, 0.4, 9.0]])
  force = np.full((2, 4), 20.0)
  speed = np.arange(8.0).reshape(2, 4)
  rows = band_rows(distance, alive, {"r_explore": explore}, force, speed, at_target=0.075)
  assert [(r["from_m"], r["to_m"]) for r in rows] == [(0.0, 0.075), (0.075, 0.15), (0.15, 0.3), (0.3, 0.6), (0.6, None)]
  assert [r["world_steps"] for r in rows] == [2, 2, 1, 1, 1] and sum(r["share"] for r in rows) == pytest.approx(1.0)
  assert rows[0]["r_explore"] == pytest.approx(0.75) and rows[1]["r_explore"] == pytest.approx(0.8)
  assert rows[1]["base_speed_mps"] == pytest.approx((1.0 + 5.0) / 2) and rows[4]["r_explore"] == pytest.approx(0.2)
  empty = band_rows(distance, np.zeros_like(alive), {"r_explore": explore}, force, speed, at_target=0.075)
  assert all(r["world_steps"] == 0 and r["r_explore"] is None for r in empty)


def test_box_terms_reads_a_box_policy_with_another_reward_and_refuses_a_walker(trained, tmp_path, capsys):
  from tests.helpers import WALKING_G1

  main_ = bench_module("box_terms").main
  out = tmp_path / "terms"
  args = ["--checkpoint", str(trained / "model.pt"), "--trials", "3", "--seconds", "0.2", "--device", "cpu"]
  assert main_([*args, "--task-options", "--box.explore-at-target max", "--out", str(out)]) == 0
  result = json.loads((out / "box_terms.json").read_text())
  assert result["explore_at_target"] == "max" and result["device"] == "cpu" and result["trials"] == 3
  assert sum(r["world_steps"] for r in result["bands"]) > 0 and "band (m)" in capsys.readouterr().out
  with pytest.raises(SystemExit, match="is a g1-flat policy, no box transport"):
    main_(["--checkpoint", str(WALKING_G1), "--device", "cpu", "--out", str(tmp_path / "walker")])


def test_the_viewer_shows_every_world_the_built_box(capsys):
  """The live viewer draws the model's one box: a policy trained with --box.size-range is viewed
  with --box.size in every world (said in one line); other configs pass unchanged."""
  import dataclasses

  from catwarp.cli import one_box_size
  from catwarp.tasks import task_entry

  cfg = task_entry("g1-box").config()
  assert one_box_size(cfg) is cfg
  ranged = dataclasses.replace(cfg, box=dataclasses.replace(cfg.box, size_range=(0.11, 0.24)))
  shown = one_box_size(ranged)
  assert shown.box.size_range == (0.0, 0.0) and shown.box.size == cfg.box.size and not shown.box.sizes_randomized
  assert "every world's box is --box.size 0.19 m (trained on 0.11-0.24 m" in capsys.readouterr().out
  gated = dataclasses.replace(cfg, box=dataclasses.replace(ranged.box, variety_from=0.4))
  assert one_box_size(gated).box.variety_from == 0.0  # it gated the size range alone
  one_box_size(gated).box.validate()
  both = dataclasses.replace(gated, box=dataclasses.replace(gated.box, long_share=0.3))
  assert one_box_size(both).box.variety_from == 0.4 and one_box_size(both).box.long_share == 0.3
  flat = task_entry("g1-flat").config()
  assert one_box_size(flat) is flat
