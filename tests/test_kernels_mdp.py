"""Episode, action, command, reset and cart-pole kernels against numpy on hand-made inputs."""

import numpy as np
import warp as wp

from catwarp.kernels import cartpole as cp_k
from catwarp.kernels import feet as feet_k
from catwarp.kernels import locomotion as loco_k
from catwarp.kernels import mdp
from catwarp.kernels.ground import flat_ground
from catwarp.kernels.mdp import Stat
from tests.helpers import f32, feet, gait, i32, joints, launch


def test_actions_to_ctrl_is_eq4_with_clipping_and_holds_undriven_actuators():
  actuator_action = i32([1, -1, 0])  # actuator 2 takes action 0, actuator 0 action 1, actuator 1 none
  default = f32([0.1, 0.2, 0.3])
  actions = f32([[1.0, -2.0], [9.0, 0.0]])
  ctrl = f32([[7.0, 7.0, 7.0], [7.0, 7.0, 7.0]])
  launch(mdp.actions_to_ctrl_kernel, (2, 3), [actuator_action, default, 0.25, 5.0, actions, ctrl])
  # ctrl[a] = q0[a] + 0.25 * clip(action, -5, 5); the undriven actuator 1 gets its keyframe target 0.2
  np.testing.assert_allclose(ctrl.numpy(), [[0.1 - 0.5, 0.2, 0.3 + 0.25], [0.1, 0.2, 0.3 + 1.25]], rtol=1e-6)


def test_done_kernel_bookkeeping():
  n = 4
  terminated = i32([0, 1, 0, 1])  # world 3: terminated by nonfinite_kernel
  reward = f32([1.0, 2.0, 3.0, 4.0])
  delta = f32([0.0, 0.5, 0.25, 0.0])
  overflow = i32([0, 0, 512, 1024])  # the solver's and the line search's iteration limits: no overflow
  episode_step = i32([5, 7, 9, 0])  # world 2 reaches max_episode_steps = 10
  episode_return = f32([10.0, 20.0, 30.0, 0.0])
  done, timeout = wp.zeros(n, dtype=int, device="cpu"), wp.zeros(n, dtype=int, device="cpu")
  metrics = np.array([[0.5, -1.0], [0.25, 2.0], [1.0, 0.0], [0.0, 3.0]], np.float32)  # a task's two metrics
  stats = wp.zeros((n, Stat.SIZE + 2), dtype=float, device="cpu")
  stats.fill_(1.0)  # rows accumulate: every figure below is one more than this step's
  launch(
    mdp.done_kernel,
    n,
    [10, 2, terminated, reward, delta, f32(metrics), overflow, episode_step, episode_return, done, timeout, stats],
  )  # fmt: skip
  np.testing.assert_array_equal(done.numpy(), [0, 1, 1, 1])
  np.testing.assert_array_equal(timeout.numpy(), [0, 0, 1, 0])
  np.testing.assert_array_equal(episode_step.numpy(), [6, 0, 0, 0])
  np.testing.assert_allclose(episode_return.numpy(), [11.0, 0.0, 0.0, 0.0])
  np.testing.assert_array_equal(overflow.numpy(), [0, 0, 0, 0])
  rows = stats.numpy() - 1.0  # each world's own row: (n, Stat.SIZE)
  np.testing.assert_array_equal(rows[:, Stat.EPISODES], [0, 1, 1, 1])
  np.testing.assert_array_equal(rows[:, Stat.FALLS], [0, 1, 0, 1])
  np.testing.assert_array_equal(rows[:, Stat.TIMEOUTS], [0, 0, 1, 0])
  np.testing.assert_allclose(rows[:, Stat.RETURN_SUM], [0.0, 22.0, 33.0, 4.0])
  np.testing.assert_array_equal(rows[:, Stat.LENGTH_SUM], [0, 8, 10, 1])
  np.testing.assert_array_equal(rows[:, Stat.STEPS], [1, 1, 1, 1])
  np.testing.assert_allclose(rows[:, Stat.REWARD_SUM], reward.numpy())
  np.testing.assert_allclose(rows[:, Stat.DELTA_SUM], delta.numpy())
  np.testing.assert_array_equal(rows[:, Stat.OVERFLOW_WORLDS], 0)
  np.testing.assert_array_equal(rows[:, Stat.SOLVER_LIMIT], [0, 0, 1, 1])
  np.testing.assert_allclose(rows[:, Stat.SIZE :], metrics)  # the task's metrics after the fixed columns
  # a real buffer overflow (NEFC) ends the episode like a fall and is counted
  launch(
    mdp.done_kernel,
    1,
    [10, 0, i32([0]), f32([0.0]), f32([0.0]), f32(np.zeros((1, 1))), i32([1]), i32([0]), f32([0.0]), done, timeout, stats],
  )  # fmt: skip
  assert done.numpy()[0] == 1 and timeout.numpy()[0] == 0
  np.testing.assert_array_equal(stats.numpy()[:, Stat.OVERFLOW_WORLDS] - 1.0, [1, 0, 0, 0])
  np.testing.assert_array_equal(stats.numpy()[:, Stat.SOLVER_LIMIT] - 1.0, [0, 0, 1, 1])


def test_nonfinite_worlds_are_contained_before_c_max_and_the_update_see_them():
  # world 1: NaN in qvel; world 2: inf in its reward; world 3: NaN in one constraint; world 0 is fine
  n, nq, nv, nc = 4, 2, 2, 3
  qpos, qvel = np.zeros((n, nq), np.float32), np.ones((n, nv), np.float32)
  qvel[1, 1] = np.nan
  reward = f32([1.0, 2.0, np.inf, 4.0])
  c = np.full((n, nc), 0.5, np.float32)
  c[3, 2] = np.nan
  c, terminated = f32(c), i32([0, 0, 0, 0])
  nonfinite = wp.zeros(n, dtype=int, device="cpu")
  stats = wp.zeros((n, Stat.SIZE), dtype=float, device="cpu")
  launch(mdp.nonfinite_kernel, n, [nq, nv, nc, f32(qpos), f32(qvel), reward, c, terminated, nonfinite, stats])
  np.testing.assert_array_equal(nonfinite.numpy(), [0, 1, 1, 1])
  np.testing.assert_array_equal(terminated.numpy(), [0, 1, 1, 1])
  np.testing.assert_array_equal(reward.numpy(), [1.0, 0.0, 0.0, 0.0])
  np.testing.assert_array_equal(c.numpy(), [[0.5] * 3, [0.0] * 3, [0.0] * 3, [0.0] * 3])
  np.testing.assert_array_equal(stats.numpy()[:, Stat.NAN_WORLDS], [0, 1, 1, 1])
  rows = f32(np.arange(8).reshape(4, 2))
  launch(mdp.clear_rows_kernel, (4, 2), [nonfinite, rows])
  np.testing.assert_array_equal(rows.numpy(), [[0, 1], [0, 0], [0, 0], [0, 0]])


def test_last_action_is_clipped_and_kept_for_the_terminal_observation():
  out = wp.zeros((2, 2), dtype=float, device="cpu")
  launch(mdp.last_action_kernel, (2, 2), [f32([[7.0, -1.0], [1.0, 1.0]]), 5.0, out])
  np.testing.assert_array_equal(out.numpy(), [[5.0, -1.0], [1.0, 1.0]])


def test_reset_physics_clears_masked_worlds_only():
  warm = f32(np.ones((2, 3)))
  xfrc = wp.array(np.ones((2, 2, 6), np.float32), dtype=wp.spatial_vector, device="cpu")
  last = f32(np.ones((2, 4)))
  launch(mdp.reset_physics_kernel, 2, [3, 2, 4, i32([1, 0]), warm, xfrc, last])
  np.testing.assert_array_equal(warm.numpy(), [[0, 0, 0], [1, 1, 1]])
  np.testing.assert_array_equal(last.numpy(), [[0, 0, 0, 0], [1, 1, 1, 1]])
  assert np.all(xfrc.numpy()[0] == 0) and np.all(xfrc.numpy()[1] == 1)


def test_termination_on_height_and_tilt():
  qpos = np.zeros((3, 7), np.float32)
  qpos[:, 3] = 1.0
  qpos[:, 2] = [0.7, 0.2, 0.7]
  a = 1.2  # world 2 pitched by 1.2 rad: g_z = -cos(1.2) = -0.36 > -0.5
  qpos[2, 3:7] = [np.cos(a / 2), 0.0, np.sin(a / 2), 0.0]
  out = wp.zeros(3, dtype=int, device="cpu")
  launch(loco_k.termination_kernel, 3, [0.35, -0.5, flat_ground(), f32(qpos), f32(np.zeros((3, 6))), out])
  np.testing.assert_array_equal(out.numpy(), [0, 1, 1])
  # the height is measured from the ground: on a floor 0.4 m up, 0.7 m is 0.3 m above it
  launch(loco_k.termination_kernel, 3, [0.35, -0.5, flat_ground(0.4), f32(qpos), f32(np.zeros((3, 6))), out])
  np.testing.assert_array_equal(out.numpy(), [1, 1, 1])


def test_commands_resample_in_range_on_schedule_and_zero_small_ones():
  n = 2000
  lo, hi = wp.vec3(-0.5, -0.3, -0.5), wp.vec3(1.0, 0.3, 0.5)
  cmd = f32(np.full((n, 3), 9.0))
  steps = np.zeros(n, np.int32)
  steps[n // 2 :] = 7  # not on the 10-step schedule and not reset: keep their command
  off, table = i32([0]), f32(np.zeros((n, 3)))
  launch(loco_k.command_kernel, n, [0, 10, lo, hi, 0.1, 0.0, off, table, i32([3]), i32(steps), i32(np.zeros(n)), cmd])
  c = cmd.numpy()
  assert np.all(c[n // 2 :] == 9.0)
  fresh = c[: n // 2]
  assert np.all(fresh >= np.array([-0.5, -0.3, -0.5]) - 1e-6) and np.all(fresh <= np.array([1.0, 0.3, 0.5]) + 1e-6)
  small = (np.linalg.norm(fresh[:, :2], axis=1) < 0.1) & (np.abs(fresh[:, 2]) < 0.1)
  assert not np.any(small & np.any(fresh != 0, axis=1))  # small commands are exactly zero
  assert fresh[:, 0].std() > 0.3  # spread over the range (uniform on [-0.5, 1]: std 0.43)
  assert np.mean(np.count_nonzero(fresh, axis=1) == 1) < 0.01  # mixed commands only
  # a share of single-axis commands: that share has one non-zero component, on each axis about equally
  mixed = fresh.copy()
  launch(loco_k.command_kernel, n, [0, 10, lo, hi, 0.1, 0.5, off, table, i32([3]), i32(steps), i32(np.zeros(n)), cmd])
  some = cmd.numpy()[: n // 2]
  one = np.count_nonzero(some, axis=1) <= 1
  assert 0.45 < one.mean() < 0.55
  axes = np.argmax(some[one] != 0, axis=1)[np.any(some[one] != 0, axis=1)]
  assert all(0.25 < np.mean(axes == j) < 0.42 for j in range(3)), np.bincount(axes)
  kept = some[one] != 0
  np.testing.assert_array_equal(some[one][kept], mixed[one][kept])  # the kept component is the one sampled
  np.testing.assert_array_equal(some[~one], mixed[~one])  # the others: the same draws as without the option
  launch(loco_k.command_kernel, n, [0, 10, lo, hi, 0.1, 0.0, off, table, i32([3]), i32(steps), i32(np.ones(n)), cmd])
  assert not np.any(cmd.numpy()[n // 2 :] == 9.0)  # reset worlds resample whatever their clock
  # fixed commands (the evaluation suite): each reset or scheduled world copies its own row
  fixed = np.stack([np.arange(n), -np.arange(n), np.full(n, 0.05)], 1).astype(np.float32)
  launch(
    loco_k.command_kernel,
    n,
    [0, 10, lo, hi, 0.1, 0.0, i32([1]), f32(fixed), i32([4]), i32(steps), i32(np.zeros(n)), cmd],
  )
  np.testing.assert_array_equal(cmd.numpy()[: n // 2], fixed[: n // 2])  # on schedule (step 0)
  assert not np.any(cmd.numpy()[n // 2 :] == fixed[n // 2 :])  # off schedule: kept


def test_phase_wraps():
  phase = f32([0.1, 0.95])
  launch(loco_k.phase_kernel, 2, [0.1, phase])
  np.testing.assert_allclose(phase.numpy(), [0.2, 0.05], atol=1e-6)


def test_reset_kernel_keyframe_noise_heading_and_feet():
  n, nq, nv = 64, 9, 8
  key = np.array([0, 0, 0.78, 1, 0, 0, 0, 0.3, -0.2], np.float32)
  qpos, qvel = f32(np.full((n, nq), 5.0)), f32(np.full((n, nv), 5.0))
  phase = wp.zeros(n, dtype=float, device="cpu")
  foot = feet(n, 2, apex=np.full((n, 2), 3.0), last_apex=np.full((n, 2), 3.0), swing_time=np.full((n, 2), 3.0))
  mask = np.ones(n, np.int32)
  mask[0] = 0
  origin = np.zeros((n, 2), np.float32)
  origin[1] = [3.0, -2.0]  # world 1 spawns elsewhere: its own tile, later
  launch(
    loco_k.reset_kernel,
    n,
    [0, nq, nv, joints(), gait((0.0, 0.5)), f32(key), 0.1, 2 * np.pi, flat_ground(0.25), wp.array(origin, dtype=wp.vec2, device="cpu"),
     i32([0]), i32(mask), qpos, qvel, phase, foot],
  )  # fmt: skip
  q, v = qpos.numpy(), qvel.numpy()
  assert np.all(q[0] == 5.0) and np.all(v[0] == 5.0)  # unmasked world untouched
  np.testing.assert_allclose(
    q[1, :3], [3.0, -2.0, key[2] + 0.25], rtol=1e-6
  )  # its origin, the keyframe's height above ground
  q, v = q[2:], v[2:]
  assert np.all(v == 0) and np.allclose(q[:, :3], key[:3] + [0, 0, 0.25])
  assert np.all(np.abs(q[:, 7:] - key[7:]) <= 0.1 + 1e-6) and q[:, 7:].std() > 0.02
  np.testing.assert_allclose(np.linalg.norm(q[:, 3:7], axis=1), 1.0, rtol=1e-6)
  assert np.all(q[:, 4:6] == 0)  # heading only: rotation about z
  prev, apex, swing = foot.contact_prev.numpy(), foot.apex.numpy(), foot.swing_time.numpy()
  assert np.all(prev[1:] == feet_k.SPAWNED) and np.all(apex[1:] == 0) and np.all(swing[1:] == 0)
  assert np.all((phase.numpy()[1:] >= 0) & (phase.numpy()[1:] < 1))


def test_cartpole_kernels():
  qpos = f32([[0.2, 0.1], [-0.7, 0.0], [0.0, 0.9]])
  qvel = f32([[1.0, 0.0], [0.5, 0.0], [0.0, 0.0]])
  reward, terminated = wp.zeros(3, dtype=float, device="cpu"), wp.zeros(3, dtype=int, device="cpu")
  c = wp.zeros((3, 1), dtype=float, device="cpu")
  launch(cp_k.cartpole_evaluate_kernel, 3, [0.5, 1.0, 0.6, qpos, qvel, reward, c, terminated])
  q, v = qpos.numpy(), qvel.numpy()
  np.testing.assert_allclose(reward.numpy(), np.cos(q[:, 1]) + np.exp(-np.abs(v[:, 0] - 1.0) / 0.25), rtol=1e-6)
  np.testing.assert_allclose(c.numpy()[:, 0], np.abs(q[:, 0]) - 0.5, rtol=1e-6)
  np.testing.assert_array_equal(terminated.numpy(), [0, 0, 1])
  obs = wp.zeros((3, 5), dtype=float, device="cpu")
  launch(cp_k.cartpole_observe_kernel, 3, [0, qpos, qvel, i32([0, 0, 0]), obs])
  np.testing.assert_allclose(
    obs.numpy(), np.stack([q[:, 0], np.sin(q[:, 1]), np.cos(q[:, 1]), v[:, 0], v[:, 1]], 1), rtol=1e-6
  )


def test_every_kernel_module_compiles_forward_only():
  # no kernel of ours is differentiated: adjoint code would only lengthen the first compilation
  import importlib
  import pkgutil

  import catwarp.kernels

  names = [m.name for m in pkgutil.iter_modules(catwarp.kernels.__path__)]
  assert {"mdp", "locomotion", "constraints", "feet", "cat"} <= set(names)
  for name in names:
    module = importlib.import_module(f"catwarp.kernels.{name}")
    assert wp.get_module(module.__name__).options["enable_backward"] is False, name
