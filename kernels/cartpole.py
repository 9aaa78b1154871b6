"""Cart-pole kernels: a tiny CaT task that exercises the whole machinery on the CPU.

qpos = (x, theta), qvel = (xdot, thetadot); theta = 0 is upright.
Observation (5,): (x, sin theta, cos theta, xdot, thetadot). Constraint layout: cart_position (1,).
"""

import warp as wp

wp.set_module_options({"enable_backward": False})  # forward only: no adjoint code to compile


@wp.kernel
def cartpole_evaluate_kernel(
  # Model:
  x_lim: float,
  target_speed: float,
  fall_angle: float,
  # Data in:
  qpos_in: wp.array2d(dtype=float),
  qvel_in: wp.array2d(dtype=float),
  # Out:
  reward_out: wp.array(dtype=float),
  c_out: wp.array2d(dtype=float),
  terminated_out: wp.array(dtype=int),
):
  """r = cos(theta) + exp(-|xdot - v^des| / 0.25): upright while driving right; c = |x| - x_lim."""
  worldid = wp.tid()
  x = qpos_in[worldid, 0]
  theta = qpos_in[worldid, 1]
  reward_out[worldid] = wp.cos(theta) + wp.exp(-wp.abs(qvel_in[worldid, 0] - target_speed) / 0.25)
  c_out[worldid, 0] = wp.abs(x) - x_lim
  terminated_out[worldid] = int(wp.abs(theta) > fall_angle)


@wp.kernel
def cartpole_observe_kernel(
  # Model:
  only_reset: int,
  # Data in:
  qpos_in: wp.array2d(dtype=float),
  qvel_in: wp.array2d(dtype=float),
  done_in: wp.array(dtype=int),
  # Out:
  obs_out: wp.array2d(dtype=float),
):
  worldid = wp.tid()
  if only_reset != 0 and done_in[worldid] == 0:
    return
  obs_out[worldid, 0] = qpos_in[worldid, 0]
  obs_out[worldid, 1] = wp.sin(qpos_in[worldid, 1])
  obs_out[worldid, 2] = wp.cos(qpos_in[worldid, 1])
  obs_out[worldid, 3] = qvel_in[worldid, 0]
  obs_out[worldid, 4] = qvel_in[worldid, 1]


@wp.kernel
def cartpole_reset_kernel(
  # Model:
  seed: int,
  noise: float,
  # In:
  step_counter: wp.array(dtype=int),
  mask_in: wp.array(dtype=int),
  # Out:
  qpos_out: wp.array2d(dtype=float),
  qvel_out: wp.array2d(dtype=float),
):
  """Masked worlds restart near upright at the centre, with uniform noise on every coordinate."""
  worldid = wp.tid()
  if mask_in[worldid] == 0:
    return
  rng = wp.rand_init(seed + 7919 * step_counter[0], worldid)
  for i in range(2):
    qpos_out[worldid, i] = noise * (2.0 * wp.randf(rng) - 1.0)
    qvel_out[worldid, i] = noise * (2.0 * wp.randf(rng) - 1.0)
