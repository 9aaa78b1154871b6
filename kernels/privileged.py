"""What the critic sees beyond the actor on rough terrain (paper Table II, Sec. IV-E): the base's
linear velocity in its frame and a height scan of the ground around it, both noise-free; and the
actor's copy of the shared observation with uniform noise added (Sec. IV-E: noise on the actor only).

critic_obs (N, ncobs): the actor's blocks noise-free, base_lin_vel (3) and height_scan (nscan), as
the task's critic layout places them (PrivilegedOffsets)
obs (N, nobs) = critic_obs[:, :nobs] + scale (nobs,) x U(-1, 1)
"""

import warp as wp

from catwarp.kernels.ground import Ground, ground_height
from catwarp.kernels.locomotion import base_frame

wp.set_module_options({"enable_backward": False})  # forward only: no adjoint code to compile


@wp.struct
class PrivilegedOffsets:
  """Where the critic's own blocks start in critic_obs (Layout.offsets of the critic layout)."""

  base_lin_vel: int
  height_scan: int


@wp.kernel
def privileged_kernel(
  # Model:
  ground: Ground,
  scan_points: wp.array(dtype=wp.vec2),
  only_reset: int,
  # Data in:
  qpos_in: wp.array2d(dtype=float),
  qvel_in: wp.array2d(dtype=float),
  done_in: wp.array(dtype=int),
  # Out:
  o: PrivilegedOffsets,
  critic_obs_out: wp.array2d(dtype=float),
):
  """Per world (nworld,): base_lin_vel the base-frame linear velocity, height_scan per scan point k
  (nscan,), given in the base's heading frame (x forward, y left), the base's height above the
  ground there. With only_reset, just reset worlds."""
  w = wp.tid()
  if only_reset != 0 and done_in[w] == 0:
    return
  g, v = base_frame(qpos_in, qvel_in, w)
  for j in range(3):
    critic_obs_out[w, o.base_lin_vel + j] = v[j]
  qw = qpos_in[w, 3]
  qx = qpos_in[w, 4]
  qy = qpos_in[w, 5]
  qz = qpos_in[w, 6]
  yaw = wp.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
  c = wp.cos(yaw)
  s = wp.sin(yaw)
  for k in range(scan_points.shape[0]):
    p = scan_points[k]
    x = qpos_in[w, 0] + c * p[0] - s * p[1]
    y = qpos_in[w, 1] + s * p[0] + c * p[1]
    critic_obs_out[w, o.height_scan + k] = qpos_in[w, 2] - ground_height(ground, x, y)


@wp.kernel
def obs_noise_kernel(
  # Model:
  seed: int,
  only_reset: int,
  scale: wp.array(dtype=float),
  # Data in:
  step_counter_in: wp.array(dtype=int),
  done_in: wp.array(dtype=int),
  critic_obs_in: wp.array2d(dtype=float),
  # Out:
  obs_out: wp.array2d(dtype=float),
):
  """Launched over (nworld, nobs): obs = the critic's first nobs columns + scale x U(-1, 1); the
  only_reset pass draws other numbers than the full one of the same step."""
  w, j = wp.tid()
  if only_reset != 0 and done_in[w] == 0:
    return
  x = critic_obs_in[w, j]
  if scale[j] > 0.0:
    rng = wp.rand_init(seed + 49979687 * step_counter_in[0] + only_reset, w * obs_out.shape[1] + j)
    x = x + scale[j] * (2.0 * wp.randf(rng) - 1.0)
  obs_out[w, j] = x
