"""Task-independent MDP kernels: actions to PD targets (Eq. 4), episode bookkeeping, statistics.

Statistics accumulate on the device in a float buffer `stats` of one row per world, (nworld, Stat.SIZE):
each world adds to its own row without atomics, so no two threads contend for an address. The host
sums the rows and zeroes them once per PPO iteration, so the rollout needs no host synchronisation.
"""

import functools
import operator

import mujoco_warp as mjw
import warp as wp

from catwarp.kernels.math import is_finite

wp.set_module_options({"enable_backward": False})  # forward only: no adjoint code to compile

# mujoco_warp's OverflowType bits that mean the physics ran on truncated buffers: every flag but the
# solver's iteration limits (ITERATIONS, LS_ITERATIONS), which are no overflow: the step is usable,
# only less converged; they are counted apart (SOLVER_LIMIT_MASK).
SOLVER_LIMIT_MASK = int(mjw.OverflowType.ITERATIONS) | int(mjw.OverflowType.LS_ITERATIONS)
OVERFLOW_MASK = functools.reduce(operator.or_, (int(f) for f in mjw.OverflowType)) & ~SOLVER_LIMIT_MASK


class Stat:
  """Column indices into the `stats` buffer, shape (nworld, Stat.SIZE + nmetric): these task-independent
  sums first, then one column per metric the task declares (`Task.metrics`), at Stat.SIZE + j."""

  EPISODES = 0  # finished episodes
  RETURN_SUM = 1  # sum of undiscounted episode returns of finished episodes
  LENGTH_SUM = 2  # sum of their lengths (policy steps)
  FALLS = 3  # episodes ended by a real termination
  TIMEOUTS = 4  # episodes ended by the time limit
  NAN_WORLDS = 5  # world-steps whose state was not finite (reset immediately)
  OVERFLOW_WORLDS = 6  # world-steps whose contact/constraint buffers overflowed
  STEPS = 7  # world-steps taken
  DELTA_SUM = 8  # sum of CaT delta
  REWARD_SUM = 9  # sum of rewards
  SOLVER_LIMIT = 10  # world-steps whose constraint solver or line search hit its iteration limit
  SIZE = 11


@wp.kernel
def actions_to_ctrl_kernel(
  # Model:
  actuator_action: wp.array(dtype=int),
  default_ctrl: wp.array(dtype=float),
  action_scale: float,
  action_clip: float,
  # In:
  actions_in: wp.array2d(dtype=float),
  # Out:
  ctrl_out: wp.array2d(dtype=float),
):
  """PD position target of every actuator (launched over (nworld, nu)): q_0 + alpha * a_k (Eq. 4)
  for an actuator the policy drives (actuator_action[a] = k >= 0), q_0 (the keyframe's ctrl) for the
  others, which hold the keyframe pose."""
  worldid, actid = wp.tid()
  target = default_ctrl[actid]
  k = actuator_action[actid]
  if k >= 0:
    target += action_scale * wp.clamp(actions_in[worldid, k], -action_clip, action_clip)
  ctrl_out[worldid, actid] = target


@wp.kernel
def tick_kernel(step_counter_inout: wp.array(dtype=int)):
  step_counter_inout[0] = step_counter_inout[0] + 1


@wp.func
def add_to_row(stats: wp.array2d(dtype=float), worldid: int, column: int, value: float):
  """One world's own row of `stats`: no other thread writes it, so no atomic is needed."""
  stats[worldid, column] = stats[worldid, column] + value


@wp.kernel
def nonfinite_kernel(
  # Model:
  nq: int,
  nv: int,
  ncstr: int,
  # Data in:
  qpos_in: wp.array2d(dtype=float),
  qvel_in: wp.array2d(dtype=float),
  # In/out:
  reward_inout: wp.array(dtype=float),
  c_inout: wp.array2d(dtype=float),
  terminated_inout: wp.array(dtype=int),
  # Out:
  nonfinite_out: wp.array(dtype=int),
  # In/out (this world's row):
  stats_inout: wp.array2d(dtype=float),
):
  """Contain a world whose state (or reward, or constraints) is not finite, right after the task's
  kernels: its reward and c become 0, so that neither the batch maximum c_max nor the update sees
  them, and it terminates (its reset follows in this step). nonfinite marks its sample, which the
  update leaves out."""
  worldid = wp.tid()
  finite = is_finite(reward_inout[worldid])
  for i in range(nq):
    finite = finite and is_finite(qpos_in[worldid, i])
  for i in range(nv):
    finite = finite and is_finite(qvel_in[worldid, i])
  for k in range(ncstr):
    finite = finite and is_finite(c_inout[worldid, k])
  nonfinite_out[worldid] = int(not finite)
  if finite:
    return
  reward_inout[worldid] = 0.0
  for k in range(ncstr):
    c_inout[worldid, k] = 0.0
  terminated_inout[worldid] = 1
  add_to_row(stats_inout, worldid, Stat.NAN_WORLDS, 1.0)


@wp.kernel
def done_kernel(
  # Model:
  max_episode_steps: int,
  nmetric: int,
  # Data in:
  terminated_in: wp.array(dtype=int),
  reward_in: wp.array(dtype=float),
  delta_in: wp.array(dtype=float),
  metrics_in: wp.array2d(dtype=float),
  # In/out:
  overflow_inout: wp.array(dtype=int),
  episode_step_inout: wp.array(dtype=int),
  episode_return_inout: wp.array(dtype=float),
  # Out:
  done_out: wp.array(dtype=int),
  timeout_out: wp.array(dtype=int),
  # In/out (this world's row):
  stats_inout: wp.array2d(dtype=float),
):
  """done = terminated (a fall, or a non-finite state: nonfinite_kernel), time-out or buffer
  overflow; only time-outs are bootstrapped. Adds the step to this world's statistics, the task's
  metrics (metrics_in[w, j], j < nmetric) at Stat.SIZE + j."""
  worldid = wp.tid()
  # A world whose buffers overflowed stepped on truncated contacts/constraints: end its episode like a
  # fall (no bootstrap from a state we cannot trust) and count it; the runner aborts if it is not rare.
  overflowed = (overflow_inout[worldid] & OVERFLOW_MASK) != 0
  if overflowed:
    add_to_row(stats_inout, worldid, Stat.OVERFLOW_WORLDS, 1.0)
  if (overflow_inout[worldid] & SOLVER_LIMIT_MASK) != 0:
    add_to_row(stats_inout, worldid, Stat.SOLVER_LIMIT, 1.0)
  overflow_inout[worldid] = 0  # mujoco_warp ORs its flags in: cleared once per policy step

  step = episode_step_inout[worldid] + 1
  r = reward_in[worldid]
  ret = episode_return_inout[worldid] + r
  terminated = terminated_in[worldid] != 0 or overflowed
  timeout = (not terminated) and step >= max_episode_steps
  add_to_row(stats_inout, worldid, Stat.STEPS, 1.0)
  add_to_row(stats_inout, worldid, Stat.REWARD_SUM, r)
  add_to_row(stats_inout, worldid, Stat.DELTA_SUM, delta_in[worldid])
  for j in range(nmetric):
    add_to_row(stats_inout, worldid, Stat.SIZE + j, metrics_in[worldid, j])
  if terminated or timeout:
    add_to_row(stats_inout, worldid, Stat.EPISODES, 1.0)
    add_to_row(stats_inout, worldid, Stat.RETURN_SUM, ret)
    add_to_row(stats_inout, worldid, Stat.LENGTH_SUM, float(step))
    if terminated:
      add_to_row(stats_inout, worldid, Stat.FALLS, 1.0)
    else:
      add_to_row(stats_inout, worldid, Stat.TIMEOUTS, 1.0)
    step = 0
    ret = 0.0
  episode_step_inout[worldid] = step
  episode_return_inout[worldid] = ret
  done_out[worldid] = int(terminated or timeout)
  timeout_out[worldid] = int(timeout)


@wp.kernel
def clear_rows_kernel(mask_in: wp.array(dtype=int), rows_out: wp.array2d(dtype=float)):
  """rows_out[w, :] = 0 where mask_in[w] != 0 (launched over rows_out's shape)."""
  worldid, k = wp.tid()
  if mask_in[worldid] != 0:
    rows_out[worldid, k] = 0.0


@wp.kernel
def last_action_kernel(
  # In:
  actions_in: wp.array2d(dtype=float),
  action_clip: float,
  # Out:
  last_actions_out: wp.array2d(dtype=float),
):
  """a_t, clipped as applied: the previous action of s_{t+1}, the terminal observation included
  (reset_physics_kernel zeroes it for the worlds that reset, before their first observation)."""
  worldid, k = wp.tid()
  last_actions_out[worldid, k] = wp.clamp(actions_in[worldid, k], -action_clip, action_clip)


@wp.kernel
def reset_physics_kernel(
  # Model:
  nv: int,
  nbody: int,
  na: int,
  # In:
  mask_in: wp.array(dtype=int),
  # Out:
  qacc_warmstart_out: wp.array2d(dtype=float),
  xfrc_applied_out: wp.array2d(dtype=wp.spatial_vector),
  last_actions_out: wp.array2d(dtype=float),
):
  """Clear solver warm start, applied forces and the previous action of reset worlds (the task
  writes qpos/qvel)."""
  worldid = wp.tid()
  if mask_in[worldid] == 0:
    return
  for i in range(nv):
    qacc_warmstart_out[worldid, i] = 0.0
  for b in range(nbody):
    xfrc_applied_out[worldid, b] = wp.spatial_vector()
  for k in range(na):
    last_actions_out[worldid, k] = 0.0
