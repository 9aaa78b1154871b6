"""What the critic sees beyond the actor on rough terrain (paper Table II, Sec. IV-E), noise-free:
the base's linear velocity in its frame and a height scan of the ground around it
(privileged_kernel), and the rest of Table II (feet_privileged_kernel): the world's randomised
ground friction, the base's height above the ground, each foot's contact force, swing time, height
and the apex of its last swing. Then the actor's copy of the shared observation with uniform noise
added (Sec. IV-E: noise on the actor only).

critic_obs (N, ncobs): the actor's blocks noise-free, base_lin_vel (3), height_scan (nscan),
friction (1), base_height (1), foot_force (3 nfeet), foot_swing_time, foot_height, foot_last_apex
(nfeet each), as the task's critic layout places them (PrivilegedOffsets, FeetPrivilegedOffsets)
obs (N, nobs) = critic_obs[:, :nobs] + scale (nobs,) x U(-1, 1)
"""

import warp as wp

from catwarp.kernels.feet import FeetState, ground_contact_foot
from catwarp.kernels.ground import Ground, ground_height
from catwarp.kernels.locomotion import base_frame, heading_frame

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
  yaw, c, s = heading_frame(qpos_in[w, 3], qpos_in[w, 4], qpos_in[w, 5], qpos_in[w, 6])
  for k in range(scan_points.shape[0]):
    p = scan_points[k]
    x = qpos_in[w, 0] + c * p[0] - s * p[1]
    y = qpos_in[w, 1] + s * p[0] + c * p[1]
    critic_obs_out[w, o.height_scan + k] = qpos_in[w, 2] - ground_height(ground, x, y)


@wp.struct
class FeetPrivilegedOffsets:
  """Where the rest of Table II starts in critic_obs."""

  friction: int
  base_height: int
  foot_force: int  # 3 per foot: x, y in the base's heading frame, z up
  foot_swing_time: int
  foot_height: int
  foot_last_apex: int


@wp.kernel
def foot_force_kernel(
  # Model:
  geom_foot: wp.array(dtype=int),
  geom_ground: wp.array(dtype=int),
  # Data in:
  nacon_in: wp.array(dtype=int),
  contact_geom_in: wp.array(dtype=wp.vec2i),
  contact_worldid_in: wp.array(dtype=int),
  contact_force_in: wp.array(dtype=wp.spatial_vector),
  # Out (zeroed before):
  foot_force_out: wp.array2d(dtype=wp.vec3),
):
  """One thread per pool contact: a foot's contact with the ground adds the ground's force on the
  foot (world frame; contact_force_in is mujoco_warp.contact_force's, the force on geom 1 of the
  pair: negated when the foot is geom 0) to foot_force_out (nworld, nfeet)."""
  cid = wp.tid()
  if cid >= nacon_in[0]:
    return
  fs = ground_contact_foot(geom_foot, geom_ground, contact_geom_in[cid])
  if fs[0] < 0:
    return
  sign = float(1.0)
  if fs[1] == 0:
    sign = -1.0
  wp.atomic_add(foot_force_out, contact_worldid_in[cid], fs[0], sign * wp.spatial_top(contact_force_in[cid]))


@wp.kernel
def feet_privileged_kernel(
  # Model:
  ground: Ground,
  ground_geom: int,
  geom_friction: wp.array2d(dtype=wp.vec3),
  only_reset: int,
  # Data in:
  qpos_in: wp.array2d(dtype=float),
  done_in: wp.array(dtype=int),
  foot_force_in: wp.array2d(dtype=wp.vec3),
  feet: FeetState,
  # Out:
  o: FeetPrivilegedOffsets,
  critic_obs_out: wp.array2d(dtype=float),
):
  """Per world (nworld,): the sliding friction of the ground (geom ground_geom of this world's
  model: randomisation draws one per world), the base's height above the ground below it, and per
  foot f its contact force (foot_force_kernel's, x and y turned into the base's heading frame), its
  swing time (s, 0 in contact), its height above the ground and the apex of its last swing (m).
  With only_reset, just reset worlds, their contact forces 0 (no step has solved their contacts yet)."""
  w = wp.tid()
  if only_reset != 0 and done_in[w] == 0:
    return
  critic_obs_out[w, o.friction] = geom_friction[w % geom_friction.shape[0], ground_geom][0]
  critic_obs_out[w, o.base_height] = qpos_in[w, 2] - ground_height(ground, qpos_in[w, 0], qpos_in[w, 1])
  yaw, c, s = heading_frame(qpos_in[w, 3], qpos_in[w, 4], qpos_in[w, 5], qpos_in[w, 6])
  for f in range(foot_force_in.shape[1]):
    F = foot_force_in[w, f]
    if only_reset != 0:
      F = wp.vec3(0.0)
    critic_obs_out[w, o.foot_force + 3 * f + 0] = c * F[0] + s * F[1]
    critic_obs_out[w, o.foot_force + 3 * f + 1] = -s * F[0] + c * F[1]
    critic_obs_out[w, o.foot_force + 3 * f + 2] = F[2]
    critic_obs_out[w, o.foot_swing_time + f] = feet.swing_time[w, f]
    critic_obs_out[w, o.foot_height + f] = feet.height[w, f]
    critic_obs_out[w, o.foot_last_apex + f] = feet.last_apex[w, f]


@wp.kernel
def obs_noise_kernel(
  # Model:
  seed: int,
  only_reset: int,
  scale: wp.array(dtype=float),
  critic_noise: int,
  # Data in:
  step_counter_in: wp.array(dtype=int),
  done_in: wp.array(dtype=int),
  # In and out:
  critic_obs: wp.array2d(dtype=float),
  # Out:
  obs_out: wp.array2d(dtype=float),
):
  """Launched over (nworld, nobs): obs = the critic's first nobs columns + scale x U(-1, 1); the
  only_reset pass draws other numbers than the full one of the same step. critic_noise != 0 writes
  the noisy value back into the critic's column too (the paper's baseline critic, which sees the
  actor's noisy inputs; Sec. IV-E)."""
  w, j = wp.tid()
  if only_reset != 0 and done_in[w] == 0:
    return
  x = critic_obs[w, j]
  if scale[j] > 0.0:
    rng = wp.rand_init(seed + 49979687 * step_counter_in[0] + only_reset, w * obs_out.shape[1] + j)
    x = x + scale[j] * (2.0 * wp.randf(rng) - 1.0)
    if critic_noise != 0:
      critic_obs[w, j] = x
  obs_out[w, j] = x
