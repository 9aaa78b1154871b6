"""Small Warp functions shared by the kernels. Quaternions are MuJoCo's (w, x, y, z)."""

import warp as wp

wp.set_module_options({"enable_backward": False})  # forward only: no adjoint code to compile


@wp.func
def quat_rotate_inv(qw: float, qx: float, qy: float, qz: float, v: wp.vec3) -> wp.vec3:
  """R(q)^T v: a world vector expressed in the frame of unit quaternion q."""
  u = wp.vec3(-qx, -qy, -qz)
  t = 2.0 * wp.cross(u, v)
  return v + qw * t + wp.cross(u, t)


@wp.func
def is_finite(x: float) -> bool:
  return not (wp.isnan(x) or wp.isinf(x))
