"""The evaluation suite's measurement on scripted base states, and the suite end to end on the CPU."""

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from catwarp import suite
from tests.helpers import WALKING_G1

CKPT = WALKING_G1


def yaw_quat(yaw):
  return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def test_base_velocity_rotates_the_world_velocity_into_the_base_frame():
  rng = np.random.default_rng(0)
  q = rng.normal(size=(5, 4))
  q /= np.linalg.norm(q, axis=1, keepdims=True)
  qpos = np.concatenate([np.zeros((5, 3)), q], 1)
  qvel = rng.normal(size=(5, 6))
  v, wz = suite.base_velocity(torch.tensor(qpos), torch.tensor(qvel))
  for i in range(5):
    w, x, y, z = q[i]
    r = np.array([
      [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip
    np.testing.assert_allclose(v[i].numpy(), r.T @ qvel[i, :3], atol=1e-12)
  np.testing.assert_array_equal(wz.numpy(), qvel[:, 5])


def scripted_meter(case_list, commands, case_of, settle=2, push_step=4, window=3):
  return suite.Meter(
    case_list, torch.tensor(commands, dtype=torch.float64), torch.tensor(case_of), settle, push_step, window
  )


def test_meter_gives_the_known_errors_of_a_scripted_base():
  # Case 0 commands 0.6 m/s forward; its two worlds face yaw 0.7 rad and move at 0.5 m/s along their
  # own heading (a world-frame velocity), with a lateral sway of +-0.1 m/s and yaw rate 0.05 rad/s.
  # Case 1 commands a 0.5 rad/s turn; its world turns at 0.3 and drifts 0.2 m/s to its left.
  cases = (suite.Case("fwd", (0.6, 0.0, 0.0)), suite.Case("turn", (0.0, 0.0, 0.5)))
  commands = [[0.6, 0, 0], [0.6, 0, 0], [0, 0, 0.5]]
  meter = scripted_meter(cases, commands, [0, 0, 1])
  yaw = 0.7
  heading, left = np.array([math.cos(yaw), math.sin(yaw)]), np.array([-math.sin(yaw), math.cos(yaw)])
  steps = 10
  for t in range(steps):
    sway = 0.1 if t % 2 else -0.1
    qpos = np.array([[0, 0, 0.7, *yaw_quat(yaw)]] * 3)
    qvel = np.zeros((3, 6))
    qvel[0, :2] = qvel[1, :2] = 0.5 * heading + sway * left
    qvel[0:2, 5] = 0.05
    qvel[2, :2] = 0.2 * left
    qvel[2, 5] = 0.3
    zeros = torch.zeros(3, dtype=torch.int32)
    meter.record(torch.tensor(qpos), torch.tensor(qvel), None, zeros, zeros)
  rows = {r["name"]: r for r in meter.summary()}
  fwd, turn = rows["fwd"], rows["turn"]
  # 8 measured steps (after the 2-step settle): the sway averages out of the trial mean
  assert fwd["v_xy_error"] == pytest.approx(0.1)  # || (0.5, 0) - (0.6, 0) ||
  assert fwd["v_x_mae"] == pytest.approx(0.1) and fwd["v_y_mae"] == pytest.approx(0.1)  # sway counted per step
  assert fwd["yaw_rate_error"] == pytest.approx(0.05) and fwd["yaw_rate_mae"] == pytest.approx(0.05)
  assert fwd["track_lin"] == pytest.approx(math.exp(-math.hypot(0.1, 0.1) / 0.25))
  assert turn["v_xy_error"] == pytest.approx(0.2) and turn["v_y_mae"] == pytest.approx(0.2)
  assert turn["yaw_rate_error"] == pytest.approx(0.2)
  # the signed mean: fwd too slow by 0.1 and turning 0.05 too much, turn drifting left, turning too little
  assert fwd["v_error_mean"] == pytest.approx([-0.1, 0.0, 0.05], abs=1e-9)
  assert turn["v_error_mean"] == pytest.approx([0.0, 0.2, -0.2], abs=1e-9)
  assert fwd["falls"] == turn["falls"] == 0.0 and fwd["trials"] == 2 and turn["measured_trials"] == 1


def test_meter_gives_the_falls_after_a_kick_by_its_direction_against_the_heading():
  """set_kicks: each kick's sector (forward, left, backward, right, +-45 degrees) against the base's
  yaw at the kick; the summary's falls after it per sector, over all trials and per label."""
  cases = (suite.Case("push", (0.6, 0.0, 0.0), push=0.6),)
  meter = scripted_meter(cases, [[0.6, 0, 0]] * 5, [0] * 5)
  yaw = np.array([0.0, 0.0, math.pi / 2, 0.0, -math.pi / 2])
  qpos = torch.tensor([[0, 0, 0.7, *yaw_quat(a)] for a in yaw], dtype=torch.float64)
  # world-frame kicks: 0 ahead of a base facing +x; 1 29 degrees off its front (forward still); 2 -y
  # behind a base facing +y; 3 +y, left of a base facing +x; 4 11 degrees off the front of one facing -y
  kick = torch.tensor([[1, 0], [0.9, 0.5], [0, -1], [0, 1], [0.2, -1]], dtype=torch.float64)
  meter.set_kicks(qpos, kick)
  assert meter.kick_sector.tolist() == [0, 0, 2, 1, 0]
  fall_step = {0: 5, 2: 6}  # worlds 0 and 2 fall within the window (kick before step 4, 3 steps)
  for t in range(8):
    done = torch.tensor([int(fall_step.get(w) == t) for w in range(5)])
    meter.record(qpos, torch.zeros((5, 6), dtype=torch.float64), None, done, torch.zeros(5, dtype=torch.int32))
  (row,) = meter.summary(np.array(["a", "a", "b", "b", "b"]))
  by_direction = row["falls_after_push_by_direction"]
  assert math.isnan(by_direction.pop("right"))  # no kick from the right: nothing measured
  assert by_direction == {"forward": pytest.approx(1 / 3), "left": 0.0, "backward": 1.0}
  assert row["kicks_by_direction"] == {"forward": 3, "left": 1, "backward": 1, "right": 0}
  by = row["falls_after_push_by_kind_direction"]
  assert by["a"]["forward"] == 0.5 and by["b"]["backward"] == 1.0 and by["b"]["forward"] == 0.0
  assert "falls_after_push_by_direction" not in scripted_meter(cases, [[0.6, 0, 0]], [0]).summary()[0]  # no kick set


def test_meter_counts_falls_and_falls_after_a_push():
  # One push case of 4 worlds, kick before step 4, window of 3 steps: world 0 falls at step 1 (before
  # the kick), world 1 at step 5 (within the window), world 2 at step 8 (after it), world 3 never.
  cases = (suite.Case("push", (0.6, 0.0, 0.0), push=0.6),)
  meter = scripted_meter(cases, [[0.6, 0, 0]] * 4, [0, 0, 0, 0])
  fall_step = {0: 1, 1: 5, 2: 8}
  qpos = torch.tensor([[0, 0, 0.7, 1.0, 0, 0, 0]] * 4, dtype=torch.float64)
  qvel = torch.zeros((4, 6), dtype=torch.float64)
  for t in range(10):
    done = torch.tensor([int(fall_step.get(w) == t) for w in range(4)])
    meter.record(qpos, qvel, None, done, torch.zeros(4, dtype=torch.int32))
  (row,) = meter.summary()
  assert row["falls"] == pytest.approx(3 / 4)
  assert row["falls_before_push"] == pytest.approx(1 / 4)
  assert row["falls_after_push"] == pytest.approx(1 / 3)  # of the 3 trials alive at the kick
  # per label (the rough suite's tile kinds): a's one kicked trial falls in the window, b's two do not
  (row,) = meter.summary(np.array(["a", "a", "b", "b"]))
  assert row["falls_after_push_by"] == {"a": 1.0, "b": 0.0} and row["falls_after_push"] == pytest.approx(1 / 3)
  # every trial fell before the kick: nothing measured after it (NaN), not a kick without a fall
  meter = scripted_meter(cases, [[0.6, 0, 0]] * 4, [0, 0, 0, 0])
  for t in range(10):
    meter.record(qpos, qvel, None, torch.full((4,), int(t == 2)), torch.zeros(4, dtype=torch.int32))
  (row,) = meter.summary(np.array(["a", "a", "b", "b"]))
  assert row["falls_before_push"] == 1.0 and math.isnan(row["falls_after_push"])
  assert all(math.isnan(f) for f in row["falls_after_push_by"].values())
  # a time-out is no fall, and a world that ended is no longer counted
  meter = scripted_meter(cases, [[0.6, 0, 0]] * 4, [0, 0, 0, 0])
  one = torch.tensor([1, 0, 0, 0])
  meter.record(qpos, qvel, None, one, one)
  meter.record(qpos, qvel, None, one, torch.zeros(4, dtype=torch.int32))
  assert meter.summary()[0]["falls"] == 0.0
  # the step a world falls at shows the reset's state: it counts for the constraints, not the errors
  cases = (suite.Case("fwd", (0.6, 0.0, 0.0)),)
  meter = suite.Meter(cases, torch.tensor([[0.6, 0, 0]], dtype=torch.float64), torch.tensor([0]), 0, 99, 1,
                      {"height": slice(0, 1)}, torch.tensor([False]))  # fmt: skip
  walking = torch.tensor([[0.6, 0, 0, 0, 0, 0]], dtype=torch.float64)
  for t in range(5):
    fell = torch.tensor([int(t == 4)])
    qv = torch.zeros_like(walking) if t == 4 else walking  # the reset zeroed the velocity
    meter.record(qpos[:1], qv, torch.tensor([[1.0 if t == 4 else -1.0]]), fell, torch.zeros(1, dtype=torch.int32))
  (row,) = meter.summary()
  assert row["falls"] == 1.0 and row["v_xy_error"] == pytest.approx(0.0) and row["v_x_mae"] == pytest.approx(0.0)
  assert row["track_lin"] == pytest.approx(1.0)
  # every case has its violation rates: 1 of its 5 alive steps violated the (soft) height constraint
  assert row["violation_rate"] == {"height": pytest.approx(0.2)}
  assert row["soft_violation_rate"] == pytest.approx(0.2) and row["hard_violation_rate"] == 0.0


def test_a_trial_stops_where_it_leaves_its_bounds_and_a_later_fall_is_not_its():
  """Meter.record's `inside`: world 0 leaves at step 2 and its env episode ends (a fall) at step 4;
  world 1 falls inside at step 3; world 2 stays inside. The state off the tile is not measured."""
  cases = (suite.Case("tile", (0.6, 0.0, 0.0)),)
  meter = scripted_meter(cases, [[0.6, 0, 0]] * 3, [0, 0, 0])
  qpos = torch.tensor([[0, 0, 0.7, 1.0, 0, 0, 0]] * 3, dtype=torch.float64)
  zero = torch.zeros(3, dtype=torch.int32)
  for t in range(6):
    qvel = torch.tensor([[0.6, 0, 0, 0, 0, 0]] * 3, dtype=torch.float64)
    if t >= 2:
      qvel[0, 0] = 5.0  # off the tile, world 0 runs away: never in its figures
    done = torch.tensor([int(t == 4), int(t == 3), 0])
    inside = torch.tensor([t < 2, True, True])
    meter.record(qpos, qvel, None, done, zero, inside=inside)
  (row,) = meter.summary()
  assert row["falls"] == pytest.approx(1 / 3)  # world 1's; world 0's episode end came after it left
  assert row["walked_off"] == pytest.approx(1 / 3) and row["walked_off_step"] == 2.0
  assert row["v_xy_error"] == pytest.approx(0.0) and row["v_x_mae"] == pytest.approx(0.0)
  assert meter.state_steps_all.tolist() == [2.0, 3.0, 6.0]  # 0: steps 0-1; 1: 0-2 (its fall's state is the reset's)
  assert "walked_off" not in scripted_meter(cases, [[0.6, 0, 0]], [0]).summary()[0]  # unbounded: as before
  two = (suite.Case("tile", (0.6, 0.0, 0.0)), suite.Case("free", (0.6, 0.0, 0.0)))
  meter = suite.Meter(two, torch.tensor([[0.6, 0, 0]] * 2, dtype=torch.float64), torch.tensor([0, 1]), 0, 9, 1,
                      bounded=torch.tensor([True, False]))  # fmt: skip
  meter.record(qpos[:2], qvel[:2], None, zero[:2], zero[:2], inside=torch.tensor([False, True]))
  tile, free = meter.summary()
  assert tile["walked_off"] == 1.0 and "walked_off" not in free  # only the bounded case reports it


def test_tile_bounds_hold_the_tile_cases_to_their_tile_and_free_the_others():
  from catwarp.suite import tile_bounds
  from catwarp.terrain import TerrainConfig, TerrainGrid

  grid = TerrainGrid(TerrainConfig(kinds=("flat", "slope"), levels=2, tile_size=4.0, platform=1.0))
  levels, cols = np.array([0, 1, 1, 0]), np.array([1, 0, 1, 0])
  b = tile_bounds(grid, levels, cols, 3)
  # the grid is centred on the origin, kinds along +x, levels along +y: 2 x 2 tiles of 4 m
  np.testing.assert_allclose(b[:3], [[0, 4, -4, 0], [-4, 0, 0, 4], [0, 4, 0, 4]])
  assert b.dtype == np.float32 and np.all(np.isinf(b[3])) and (b[3, 0] < 0 < b[3, 1])


def test_kind_bounds_keep_a_world_on_its_run_of_allowed_kinds():
  """Kinds lie along x (tiles of 4 m, the grid from x = -10): a world on an allowed column may walk
  over its allowed neighbours and off the grid's edge, not onto another kind."""
  from catwarp.suite import kind_bounds
  from catwarp.terrain import TerrainConfig, TerrainGrid

  kinds = ("flat", "perlin", "stairs_down", "checker", "slope")
  grid = TerrainGrid(TerrainConfig(kinds=kinds, levels=1, tile_size=4.0, platform=1.0))
  b = kind_bounds(grid, np.array([0, 1, 2, 3]), {0, 1, 3})
  inf = np.inf
  np.testing.assert_array_equal(b, [[-inf, -2.0], [-inf, -2.0], [-inf, inf], [2.0, 6.0]])
  assert np.all(np.isinf(kind_bounds(grid, np.array([0, 4]), set())))  # nothing allowed: unbounded


def test_meter_sums_the_cat_scaled_reward_until_each_trial_ends():
  """episode_return = sum_t r_t (1 - delta_t) over a trial's steps, its last (the fall) included:
  world 0 falls at step 2, world 1 lives through the 4 steps; a world that ended adds nothing."""
  cases = (suite.Case("fwd", (0.6, 0.0, 0.0)),)
  meter = scripted_meter(cases, [[0.6, 0, 0]] * 2, [0, 0])
  qpos = torch.tensor([[0, 0, 0.7, 1.0, 0, 0, 0]] * 2, dtype=torch.float64)
  qvel = torch.zeros((2, 6), dtype=torch.float64)
  rewards = [[1.0, 0.5], [0.8, 0.5], [0.6, 0.5], [9.0, 0.5]]
  deltas = [[0.0, 0.5], [0.25, 0.0], [1.0, 0.1], [0.0, 0.0]]
  for t in range(4):
    done = torch.tensor([int(t == 2), 0])
    meter.record(qpos, qvel, None, done, torch.zeros(2, dtype=torch.int32), torch.tensor(rewards[t]),
                 torch.tensor(deltas[t]))  # fmt: skip
  (row,) = meter.summary()
  w0 = 1.0 + 0.8 * 0.75 + 0.6 * 0.0  # step 3's reward belongs to the reset world: not counted
  w1 = 0.5 * 0.5 + 0.5 + 0.5 * 0.9 + 0.5
  assert row["episode_return"] == pytest.approx((w0 + w1) / 2)


def test_the_grid_spans_each_tasks_own_command_range():
  """The G1's range gives the grid its results were measured on; Solo-12's (CaT's: v_x -0.3..1.0,
  v_y +-0.7, w_z +-0.78) gives a grid inside its range that reaches every end of it; a range that
  never goes backward or sideways has no such case; the suite's world count follows the grid."""
  g1 = [(c.name, c.command) for c in suite.GRID]
  assert g1 == [
    ("forward 0.3", (0.3, 0.0, 0.0)), ("forward 0.6", (0.6, 0.0, 0.0)), ("forward 1.0", (1.0, 0.0, 0.0)),
    ("backward 0.5", (-0.5, 0.0, 0.0)), ("left 0.3", (0.0, 0.3, 0.0)), ("right 0.3", (0.0, -0.3, 0.0)),
    ("turn left 0.5", (0.0, 0.0, 0.5)), ("turn right 0.5", (0.0, 0.0, -0.5)), ("walk and turn", (0.6, 0.0, 0.3)),
    ("stand", (0.0, 0.0, 0.0)),
  ]  # fmt: skip
  assert all(c.grid for c in suite.GRID) and not any(c.grid for c in suite.PUSHES + (suite.PROTOCOL,))
  lo, hi = (-0.3, -0.7, -0.78), (1.0, 0.7, 0.78)
  solo = suite.grid(lo, hi)
  cmds = np.array([c.command for c in solo])
  assert np.all(cmds >= np.array(lo) - 1e-9) and np.all(cmds <= np.array(hi) + 1e-9)
  np.testing.assert_allclose(cmds.min(0), lo) and np.testing.assert_allclose(cmds.max(0), hi)
  assert [c.name for c in solo][3:8] == ["backward 0.3", "left 0.7", "right 0.7", "turn left 0.78", "turn right 0.78"]
  assert solo[8].command == (0.6, 0.0, 0.468)
  forward_only = [c.name for c in suite.grid((0.0, 0.0, -0.5), (1.0, 0.0, 0.5))]
  assert forward_only == ["forward 0.3", "forward 0.6", "forward 1.0", "turn left 0.5", "turn right 0.5",
                          "walk and turn", "stand"]  # fmt: skip
  cfg = suite.SuiteConfig(trials=2, protocol_trials=3)
  assert (
    suite.suite_worlds(cfg) == 2 * 13 + 3 and suite.suite_worlds(cfg, (0.0, 0.0, -0.5), (1.0, 0.0, 0.5)) == 2 * 10 + 3
  )
  from catwarp.tasks import make_task

  task = make_task("solo12-flat")
  assert task.command_range() == (lo, hi) and task.suite_worlds(cfg) == 2 * 13 + 3
  # --suite-config.grid-lo/-hi: the grid of another range than the task's (Solo-12 judged by the G1's)
  g1_grid = suite.SuiteConfig(trials=2, protocol_trials=3, grid_lo=(-0.5, -0.3, -0.5), grid_hi=(1.0, 0.3, 0.5))
  assert g1_grid.grid_range(*task.command_range()) == ((-0.5, -0.3, -0.5), (1.0, 0.3, 0.5))
  assert cfg.grid_range(*task.command_range()) == (lo, hi)
  assert task.suite_worlds(g1_grid) == suite.suite_worlds(cfg) == 2 * 13 + 3
  narrow = suite.SuiteConfig(trials=2, protocol_trials=3, grid_lo=(0.0, 0.0, -0.5), grid_hi=(1.0, 0.0, 0.5))
  assert task.suite_worlds(narrow) == 2 * 10 + 3


def test_judge_applies_every_target():
  cfg = suite.SuiteConfig()
  good = [{"name": c.name, "v_xy_error": 0.01, "yaw_rate_error": 0.02, "falls": 0.0} for c in suite.GRID]
  push = [{"name": "push 0.6", "push": 0.6, "falls": 0.0, "falls_after_push": 0.0}]
  assert suite.judge(good + push, cfg)["walks"]
  for key, bad in (("v_xy_error", 0.06), ("yaw_rate_error", 0.2), ("falls", 0.01), ("v_xy_error", math.nan)):
    rows = [dict(r) for r in good]
    rows[3][key] = bad
    verdict = suite.judge(rows + push, cfg)
    assert not verdict["walks"]
  assert not suite.judge(good + [{**push[0], "falls_after_push": 0.03}], cfg)["push_0.6"]
  assert not suite.judge(good, cfg)["push_0.6"]  # no push case measured: not met
  # a kick that most trials fell before is no pass on its survivors (h100_20261225_0549's sym1 policy:
  # every trial fell before it, and the meter then said 0.0 after it)
  assert not suite.judge(good + [{**push[0], "falls_before_push": 0.5}], cfg)["push_0.6"]
  assert not suite.judge(good + [{**push[0], "falls_before_push": 1.0, "falls_after_push": math.nan}], cfg)["push_0.6"]
  assert suite.judge(good + [{**push[0], "falls_before_push": 0.01}], cfg)["push_0.6"]
  assert suite.kick_falls({"falls_before_push": 0.02, "falls_after_push": 0.01}) == 0.02
  assert suite.kick_falls({"falls_after_push": 0.01}) == 0.01  # rows from before falls_before_push
  assert math.isnan(suite.kick_falls({}))
  # rows that say whether they are grid cases are judged by that, not by their names
  other = [{**r, "grid": True, "name": f"solo {r['name']}"} for r in good]
  assert suite.judge(other + push, cfg)["walks"]
  assert not suite.judge([{**other[0], "falls": 0.5}] + other[1:] + push, cfg)["no_falls"]
  assert not suite.judge([{**r, "grid": False} for r in good] + push, cfg)["walks"]  # no grid case: not met


def test_suite_runs_end_to_end_on_the_cpu(tmp_path):
  from catwarp.cli import main

  out = tmp_path / "suite.json"
  args = ["eval", "--checkpoint", str(CKPT), "--suite", "--device", "cpu", "--output", str(out),
          "--suite-config.trials", "1", "--suite-config.protocol-trials", "2", "--suite-config.duration-s", "3",
          "--suite-config.settle-s", "1", "--suite-config.push-time-s", "1.5", "--suite-config.push-window-s", "1"]  # fmt: skip
  assert main(args) == 0
  result = json.loads(out.read_text())
  names = [r["name"] for r in result["cases"]]
  assert names == [c.name for c in suite.cases()]
  assert sum(r["trials"] for r in result["cases"]) == 13 + 2
  fwd = result["cases"][names.index("forward 0.6")]
  assert fwd["falls"] == 0.0 and fwd["v_xy_error"] < 0.3  # the committed policy walks forward
  stand = result["cases"][names.index("stand")]
  assert fwd["v_x_mae"] != stand["v_x_mae"]  # each case tracked its own command
  assert all(0 <= r["soft_violation_rate"] <= 1 and 0 <= r["hard_violation_rate"] <= 1 for r in result["cases"])
  proto = result["cases"][names.index("paper protocol")]
  assert set(proto["violation_rate"]) == {
    "joint_upper",
    "joint_lower",
    "torque",
    "joint_velocity",
    "action_rate",
    "ori",
    "height",
    "gait",
    "clearance",
    "tilt",
  }
  assert set(result["passed"]) == {"v_xy_error", "yaw_rate_error", "no_falls", "push_0.6", "walks"}
  # the grid of a range given on the command line: forward and turns only
  args += ["--suite-config.grid-lo", "0", "0", "-0.5", "--suite-config.grid-hi", "1", "0", "0.5"]
  assert main(args) == 0
  result = json.loads(out.read_text())
  narrow = suite.cases((0.0, 0.0, -0.5), (1.0, 0.0, 0.5))
  assert [r["name"] for r in result["cases"]] == [c.name for c in narrow] and len(narrow) == 7 + 4
  assert result["config"]["grid_lo"] == [0.0, 0.0, -0.5] and result["config"]["grid_hi"] == [1.0, 0.0, 0.5]


def test_suite_refuses_a_duration_shorter_than_a_policy_step_and_bad_values():
  with pytest.raises(ValueError, match=r"--suite-config.duration-s must be at least one policy step"):
    suite.SuiteConfig(duration_s=0.01).validate(0.02)
  with pytest.raises(ValueError, match=r"--suite-config.max-v-xy-error must be finite, got nan"):
    suite.SuiteConfig(max_v_xy_error=float("nan")).validate()
  with pytest.raises(ValueError, match=r"--suite-config.trials must be >= 1, got 0"):
    suite.SuiteConfig(trials=0).validate()
  with pytest.raises(ValueError, match=r"--suite-config.grid-lo needs --suite-config.grid-hi too"):
    suite.SuiteConfig(grid_lo=(0.0, 0.0, 0.0)).validate()
  with pytest.raises(ValueError, match=r"--suite-config.grid-lo must be 3 values <= --suite-config.grid-hi"):
    suite.SuiteConfig(grid_lo=(0.0, 0.0, 1.0), grid_hi=(1.0, 0.0, 0.5)).validate()
  with pytest.raises(ValueError, match=r"^--suite-config.grid-lo: the terrain suite has no command grid"):
    suite.terrain_suite_worlds(suite.SuiteConfig(grid_lo=(0.0,) * 3, grid_hi=(1.0,) * 3), 7, 10)


def test_terrain_suite_walks_every_tile_and_gives_the_worlds_back_to_the_curriculum():
  """The rough-terrain suite on a tiny g1-rough env with a standing (zero-action) policy: one case
  per (level, kind) tile with its trials, the kick and the protocol at medium difficulty, each
  world held on its tile while the suite runs, and the curriculum on again afterwards."""
  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.suite import (
    ROUGH_PUSH,
    SuiteConfig,
    falls_up_to,
    format_table,
    run_terrain_suite,
    terrain_layout,
    terrain_passed,
    terrain_suite_worlds,
  )
  from catwarp.tasks import make_task
  from catwarp.terrain import TerrainConfig

  terrain = TerrainConfig(kinds=("flat", "perlin", "stairs_down"), levels=2, tile_size=4.0, platform=1.0)
  cfg = SuiteConfig(trials=3, protocol_trials=4, tile_trials=2, duration_s=0.4, settle_s=0.1, push_time_s=0.2,
                    push_window_s=0.2)  # fmt: skip
  n = terrain_suite_worlds(cfg, 3, 2)
  assert n == 2 * 3 * 2 + 3 + 4
  cases, sizes, levels, kinds = terrain_layout(cfg, terrain.kinds, 2)
  assert [c.name for c in cases[:3]] == ["flat L0", "perlin L0", "stairs_down L0"] and sizes[:6] == [2] * 6
  assert levels[12:].tolist() == [1] * 7  # the kick and the protocol at medium difficulty (2 // 2)
  assert kinds[15:].tolist() == [0, 1, 0, 1]  # the protocol over the paper's kinds present (flat, perlin)
  task = make_task("g1-rough", terrain=terrain)
  env = Env(task, EnvConfig(nworld=n, device="cpu", seed=1, stagger_episodes=False, episode_length_s=2.0))

  class Standing:
    def mu(self, obs):
      return torch.zeros(obs.shape[0], task.num_actions)

  r = run_terrain_suite(env, Standing(), cfg)
  assert int(task.frozen.numpy()[0]) == 0  # the curriculum is back
  np.testing.assert_array_equal(task.level.numpy(), levels)  # each world walked its tile
  np.testing.assert_array_equal(task.world_kind.numpy(), kinds)
  centres = task.grid.tile_centres()[levels * 3 + kinds]
  assert np.all(np.abs(task.spawn_origin.numpy() - centres) <= 0.4 * terrain.platform + 1e-5)
  names = [c["name"] for c in r["cases"]]
  assert len(names) == 8 and names[-2:] == [ROUGH_PUSH.name, "paper protocol"]
  assert all(c["trials"] == s for c, s in zip(r["cases"], sizes))
  t = r["terrain"]
  assert t["medium_level"] == 1 and set(t["by_kind"]) == set(terrain.kinds)
  assert all(len(v["falls"]) == 2 and len(v["v_xy_error"]) == 2 for v in t["by_kind"].values())
  for kind, v in t["by_kind"].items():  # the signed forward error of each tile's case
    assert v["v_x_bias"] == [c["v_error_mean"][0] for c in r["cases"] if c["name"] in (f"{kind} L0", f"{kind} L1")]
    assert v["yaw_rate_error"] == [c["yaw_rate_error"] for c in r["cases"] if c["name"] in (f"{kind} L0", f"{kind} L1")]
    assert all(b < -0.3 for b in v["v_x_bias"])  # a standing robot is 0.6 m/s too slow, less its sway
  assert "v_x - v_x^des by terrain level" in format_table(r)
  assert "yaw-rate error by terrain level (rad/s)" in format_table(r)
  paper = t["paper_kinds"]  # the verdict on the paper's kinds present (flat, perlin), not stairs_down
  assert paper["kinds"] == ["flat", "perlin"]
  protocol, kick = r["cases"][-1]["falls"], suite.kick_falls(r["cases"][-2])
  sub = {k: t["by_kind"][k] for k in paper["kinds"]}
  assert paper["passed"] == terrain_passed(sub, 1, protocol, kick, cfg) and not paper["passed"]["walks"]
  assert paper["up_to_medium"] == falls_up_to(sub, 1, cfg.max_terrain_falls)
  assert "on the paper's kinds alone (flat, perlin; the kick over every kind): walks no" in format_table(r)
  assert t["up_to_medium"] == falls_up_to(t["by_kind"], 1, cfg.max_terrain_falls)
  assert "up to L1: worst falls" in format_table(r)
  assert all(v["walked_off"] == [0.0, 0.0] for v in t["by_kind"].values())  # a standing robot stays on its tile
  assert "each tile's trials stop where they walk off it (0 % of them did)" in format_table(r)
  assert "walked_off" in r["cases"][0] and "walked_off" not in r["cases"][-2]  # the kick walks unbounded
  assert set(r["cases"][-2]["falls_after_push_by"]) == set(terrain.kinds)  # the kick's falls per kind
  assert f"{ROUGH_PUSH.name}, falls after the kick by kind: {terrain.kinds[0]} " in format_table(r)
  assert set(r["cases"][-2]["falls_after_push_by_kind_direction"]) == set(terrain.kinds)
  assert sum(r["cases"][-2]["kicks_by_direction"].values()) == sizes[-2]  # a standing robot: every trial kicked
  assert f"{ROUGH_PUSH.name}, falls after the kick by its direction against the heading: forward " in format_table(r)
  assert r["cases"][-1]["walked_off"] == 0.0  # the protocol: stopped only on stairs_down, beside perlin
  assert "onto a kind the paper did not use (0 % of them did)" in format_table(r)
  # a robot that stands does not track 0.6 m/s: the tracking target fails, whatever the falls
  assert not r["passed"]["medium_v_xy_error"] and not r["passed"]["walks"]
  assert r["cases"][0]["v_xy_error"] == pytest.approx(0.6, abs=0.15)
  # a standing robot does not turn: the yaw-rate target is met, and judged on the medium tiles alone
  worst_yaw = max(v["yaw_rate_error"][1] for v in t["by_kind"].values())
  assert worst_yaw <= cfg.max_yaw_rate_error and r["passed"]["medium_yaw_rate_error"]
  tight = run_terrain_suite(env, Standing(), dataclasses.replace(cfg, max_yaw_rate_error=0.5 * worst_yaw))
  assert not tight["passed"]["medium_yaw_rate_error"] and tight["passed"]["medium_v_xy_error"] is False


def test_a_flat_policy_evaluates_on_the_rough_task(tmp_path, monkeypatch):
  """--task: the g1-flat walker's actor (weights, normaliser, std) on g1-rough, whose critic has
  other inputs (left out); its suite file is named after the task; it walks forward there."""
  from catwarp.checkpoints import load_checkpoint
  from catwarp.cli import main
  from catwarp.evaluate import ACTOR_KEYS, env_and_policy_from_checkpoint, evaluate_policy

  env, policy = env_and_policy_from_checkpoint(str(CKPT), 2, "cpu", command=(0.6, 0.0, 0.0), task="g1-rough")
  assert env.task.name == "g1-rough" and env.task.num_critic_obs > env.task.num_obs == 49
  theirs, ours = load_checkpoint(str(CKPT))["policy"], policy.state_dict()
  actor = [k for k in ours if k.startswith(ACTOR_KEYS)]
  assert len(actor) >= 8 and all(torch.equal(ours[k], theirs[k]) for k in actor)
  assert ours["critic.0.weight"].shape != theirs["critic.0.weight"].shape
  r = evaluate_policy(env, policy, steps=150)  # 3 s from the platform of each world's tile
  assert r.falls == 0.0 and r.metrics["track_err"] < 0.3, r  # standing still: 0.6
  monkeypatch.chdir(tmp_path)
  assert main(["eval", "--checkpoint", str(CKPT), "--task", "g1-rough", "--trials", "2", "--duration-s", "0.5",
               "--device", "cpu"]) == 0  # fmt: skip
  assert (tmp_path / "runs" / "eval" / CKPT.parent.name / "eval_g1-rough.json").is_file()


def test_the_suite_names_the_joint_or_foot_that_violates_a_constraint():
  """violation_by_element: per element of each term with several (a joint's, a foot's), the share of
  alive steps it was violated in, only those violated at all; a term of one element has no entry.
  element_names reads a legged task's joints and feet (g1-flat: 12 joints, 2 feet)."""
  from catwarp.tasks import make_task

  cases = (suite.Case("fwd", (0.6, 0.0, 0.0)),)
  slices = {"height": slice(0, 1), "joint_lower": slice(1, 4), "tilt": slice(4, 6)}
  names = {"joint_lower": ("hip", "knee", "ankle"), "tilt": ("left_foot", "right_foot")}
  meter = suite.Meter(cases, torch.tensor([[0.6, 0, 0]], dtype=torch.float64), torch.tensor([0]), 0, 99, 1, slices,
                      torch.tensor([False, True, True, True, False, False]), None, names)  # fmt: skip
  qpos = torch.tensor([[0, 0, 0.7, 1, 0, 0, 0]], dtype=torch.float64)
  qvel = torch.zeros((1, 6), dtype=torch.float64)
  knee = [1.0, -1.0, 1.0, -1.0]  # the knee violated at 2 of 4 steps, the right foot at 1, the hip never
  for t in range(4):
    c = torch.tensor([[-1.0, -1.0, knee[t], -1.0, -1.0, 1.0 if t == 3 else -1.0]])
    meter.record(qpos, qvel, c, torch.zeros(1, dtype=torch.int32), torch.zeros(1, dtype=torch.int32))
  (row,) = meter.summary()
  assert row["violation_by_element"] == {"joint_lower": {"knee": 0.5}, "tilt": {"right_foot": 0.25}}
  assert row["violation_rate"]["joint_lower"] == 0.5 and row["violation_rate"]["height"] == 0.0
  task = make_task("g1-flat")
  got = suite.element_names(task)
  assert got["joint_lower"] == got["torque"] == task.joints and len(task.joints) == 12
  assert got["tilt"] == got["clearance"] == task.description.feet and "height" not in got


def test_task_options_evaluate_a_variant_of_the_task(tmp_path, capsys):
  """--task-options: the options of catwarp train applied on top of the checkpoint's (here --task's)
  settings, the finer heightfield of the stairs' lever (twice the vertices a tile side); an option
  the task lacks, or one its checks refuse, is one line naming --task-options or the option."""
  from catwarp.cli import main
  from catwarp.evaluate import env_and_policy_from_checkpoint, with_task_options
  from catwarp.tasks import task_entry

  base = task_entry("g1-rough").config()
  cfg = with_task_options(base, "--terrain.resolution 0.05 --terrain.levels 2")
  assert (cfg.terrain.resolution, cfg.terrain.levels) == (0.05, 2) and base.terrain.resolution == 0.1
  assert cfg.velocity == base.velocity and with_task_options(base, " ") is base
  opts = "--terrain.resolution 0.05 --terrain.levels 2"
  env, _ = env_and_policy_from_checkpoint(str(CKPT), 2, "cpu", task="g1-rough", task_options=opts)
  coarse, _ = env_and_policy_from_checkpoint(str(CKPT), 2, "cpu", task="g1-rough", task_options="--terrain.levels 2")
  nrow = lambda e: int(e.task.build_model().hfield_nrow[0])  # noqa: E731
  assert nrow(env) - 1 == 2 * (nrow(coarse) - 1)
  out = tmp_path / "e.json"
  for bad, line in (
    ("--terrain.bogus 1", "catwarp: error: --task-options '--terrain.bogus 1': "),
    ("--terrain.resolution 0.07", "catwarp: error: --terrain.resolution must divide"),
  ):
    args = ["eval", "--checkpoint", str(CKPT), "--task", "g1-rough", f"--task-options={bad}", "--device", "cpu"]
    assert main([*args, "--output", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(line), err
  assert not out.exists()


@pytest.mark.parametrize(
  "task, line",
  [
    ("nope", "--task must be one of "),
    ("solo12-flat", "--task solo12-flat: a g1-flat policy does not fit it (observation blocks: [('q', 12), "),
    ("cartpole", "--task cartpole: a g1-flat policy does not fit it (observation blocks: [('q', 12), "),
  ],
)
def test_eval_refuses_a_task_the_policy_does_not_fit(task, line, tmp_path, capsys):
  from catwarp.cli import main

  args = ["eval", "--checkpoint", str(CKPT), "--task", task, "--device", "cpu", "--output", str(tmp_path / "e.json")]
  assert main(args) == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and err[0].startswith(f"catwarp: error: {line}"), err


def test_falls_up_to_a_level_names_the_worst_tile_and_every_kind_over_the_limit():
  from catwarp.suite import falls_up_to

  nan = float("nan")
  table = {
    "flat": {"falls": [0.0, 0.0, 0.0, 0.5]},  # over the limit only above the level asked
    "stairs_up": {"falls": [0.0, 0.125, 0.25, 0.0]},
    "slope": {"falls": [0.0, 0.05, nan, 0.0]},  # at the limit is within it; no trial is not
  }
  got = falls_up_to(table, 2, 0.05)
  assert got == {"level": 2, "limit": 0.05, "worst": 0.25, "worst_at": "stairs_up L2",
                 "over_limit": ["stairs_up", "slope"]}  # fmt: skip
  assert falls_up_to(table, 1, 0.05)["over_limit"] == ["stairs_up"]
  assert falls_up_to({"flat": {"falls": [0.0]}}, 0, 0.05) == {
    "level": 0, "limit": 0.05, "worst": 0.0, "worst_at": "flat L0", "over_limit": []
  }  # fmt: skip
  empty = falls_up_to({"flat": {"falls": [nan]}}, 0, 0.05)
  assert empty["worst_at"] is None and empty["over_limit"] == ["flat"] and empty["worst"] != empty["worst"]


def test_suite_asymmetry_is_eq5_on_its_states_and_zero_for_a_mirror_symmetric_policy():
  """Each case's `asymmetry`: || mu(s) - M_a mu(M_s s) || averaged over its alive steps. The walking
  G1 is not exactly symmetric (> 0); the same actor symmetrised, (mu(s) + M_a mu(M_s s)) / 2, is
  (M_s and M_a are involutions), so its asymmetry vanishes; the Meter averages over alive steps."""
  from catwarp.evaluate import env_and_policy_from_checkpoint
  from catwarp.suite import Meter, SuiteConfig, run_suite, suite_worlds
  from catwarp.symmetry import Symmetrised, task_mirror

  cfg = SuiteConfig(trials=1, protocol_trials=1, duration_s=0.6, settle_s=0.2, push_time_s=0.3, push_window_s=0.2)
  env, policy = env_and_policy_from_checkpoint(str(CKPT), suite_worlds(cfg), "cpu")
  mirror = task_mirror(env.task, env.mjm, env.torch_device)
  with torch.inference_mode():
    raw = run_suite(env, policy, cfg)["cases"]
    sym = run_suite(env, Symmetrised(policy, mirror), cfg)["cases"]
  assert all(c["asymmetry"] > 1e-3 for c in raw)
  assert all(c["asymmetry"] < 1e-5 for c in sym)
  # the Meter's average: a world's steps count while it is alive, the step it ends at included
  case = suite.Case("a", (0.0, 0.0, 0.0))
  m = Meter([case], torch.zeros(2, 3, dtype=torch.float64), torch.zeros(2, dtype=torch.long), 0, 99, 1)
  qpos = torch.zeros(2, 7)
  qpos[:, 3] = 1.0
  qvel = torch.zeros(2, 6)
  no = torch.zeros(2, dtype=torch.bool)
  m.record(qpos, qvel, None, torch.tensor([False, True]), no, asym=torch.tensor([1.0, 3.0]))
  m.record(qpos, qvel, None, no, no, asym=torch.tensor([2.0, 100.0]))  # world 1 ended: not counted
  assert m.summary()[0]["asymmetry"] == pytest.approx((1.0 + 3.0 + 2.0) / 3)


def test_eval_symmetrize_acts_with_the_mirror_symmetrised_actor(tmp_path, monkeypatch):
  """catwarp eval --symmetrize: the suite's cases have no asymmetry left and the JSON says so; the
  protocol evaluation takes it too; a task without a mirror is one line naming the option."""
  from catwarp import evaluate
  from catwarp.cli import main

  out = tmp_path / "suite.json"
  args = ["eval", "--checkpoint", str(CKPT), "--suite", "--device", "cpu", "--output", str(out), "--symmetrize",
          "--suite-config.trials", "1", "--suite-config.protocol-trials", "1", "--suite-config.duration-s", "0.6",
          "--suite-config.settle-s", "0.2", "--suite-config.push-time-s", "0.3", "--suite-config.push-window-s", "0.2"]  # fmt: skip
  assert main(args) == 0
  result = json.loads(out.read_text())
  assert result["symmetrize"] is True and all(c["asymmetry"] < 1e-5 for c in result["cases"])
  plain = tmp_path / "eval.json"
  base = ["eval", "--checkpoint", str(CKPT), "--device", "cpu", "--trials", "2", "--duration-s", "0.4"]
  assert main([*base, "--output", str(plain), "--symmetrize"]) == 0
  assert json.loads(plain.read_text())["symmetrize"] is True

  class NoMirror:  # the G1 task stands in for a task without one
    pass

  monkeypatch.setattr(evaluate, "Mirrored", NoMirror)
  with pytest.raises(ValueError, match="^--symmetrize needs a task with a mirror"):
    evaluate.env_and_policy_from_checkpoint(str(CKPT), 1, "cpu", symmetrize=True)
