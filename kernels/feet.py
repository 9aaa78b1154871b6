"""Foot states for the gait, clearance and tilt constraints, read from MuJoCo-Warp data.

Shapes: nfeet feet per world; every per-foot buffer is (nworld, nfeet).

`contact_prev` holds the foot's ground contact at the previous policy step: 1 in contact, 0 in a
swing that began with a lift-off, SPAWNED after a reset until the foot first touches the ground. A
touchdown ends a swing, and only a swing that began with a lift-off: a foot spawned above the
ground (joint noise lifts some soles) lands without having swung, so its landing is no touchdown
and its spawn height is no apex.
"""

import warp as wp

from catwarp.kernels.ground import Ground, ground_height

wp.set_module_options({"enable_backward": False})  # forward only: no adjoint code to compile

CONTACT_DIST = 0.002  # a foot geom closer than this (m) to the ground is in contact
SPAWNED = -1  # contact_prev after a reset: no lift-off seen yet


@wp.struct
class FeetState:
  """The per-foot buffers, each (nworld, nfeet): what foot_contact_kernel and foot_state_kernel
  write and the constraints, rewards and resets read."""

  contact: wp.array2d(dtype=int)  # 1 while the foot touches the ground
  contact_prev: wp.array2d(dtype=int)  # contact at the previous step: 1, 0 (swinging) or SPAWNED
  touchdown: wp.array2d(dtype=int)  # 1 on the step a swing ends
  apex: wp.array2d(dtype=float)  # highest foot height of the swing so far, m
  last_apex: wp.array2d(dtype=float)  # apex of the last finished swing, m
  swing_time: wp.array2d(dtype=float)  # s since lift-off
  height: wp.array2d(dtype=float)  # foot frame above the ground below it, m
  tilt: wp.array2d(dtype=float)  # ||^j g_xy|| of the foot frame


def feet_state(nworld: int, nfeet: int, device=None) -> FeetState:
  """Zeroed FeetState buffers for nworld worlds of nfeet feet."""
  s = FeetState()
  for name, var in FeetState.vars.items():
    setattr(s, name, wp.zeros((nworld, nfeet), dtype=var.type.dtype, device=device))
  return s


@wp.func
def ground_contact_foot(geom_foot: wp.array(dtype=int), geom_ground: wp.array(dtype=int), g: wp.vec2i) -> wp.vec2i:
  """(foot, side) of the contact pair g: the foot (geom_foot[geom] >= 0) that touches the ground
  (geom_ground[geom] != 0) and which geom of the pair it is (0 or 1); foot -1 when the pair is not
  a foot on the ground (a foot on the other foot or a leg, say)."""
  if geom_ground[g[1]] != 0:
    return wp.vec2i(geom_foot[g[0]], 0)
  if geom_ground[g[0]] != 0:
    return wp.vec2i(geom_foot[g[1]], 1)
  return wp.vec2i(-1, 0)


@wp.kernel
def foot_contact_kernel(
  # Model:
  geom_foot: wp.array(dtype=int),
  geom_ground: wp.array(dtype=int),
  # Data in:
  nacon_in: wp.array(dtype=int),
  contact_geom_in: wp.array(dtype=wp.vec2i),
  contact_dist_in: wp.array(dtype=float),
  contact_worldid_in: wp.array(dtype=int),
  # Out:
  foot_contact_out: wp.array2d(dtype=int),
):
  """One thread per pool contact: mark the foot (geom_foot[g] >= 0) that touches the ground
  (geom_ground[g] != 0). Contacts of a foot with anything else (the other foot, a leg) do not count."""
  cid = wp.tid()
  if cid >= nacon_in[0] or contact_dist_in[cid] > CONTACT_DIST:
    return
  f = ground_contact_foot(geom_foot, geom_ground, contact_geom_in[cid])[0]
  if f < 0:
    return
  foot_contact_out[contact_worldid_in[cid], f] = 1


@wp.kernel
def foot_state_kernel(
  # Model:
  foot_body: wp.array(dtype=int),
  dt: float,
  ground: Ground,
  # Data in:
  xpos_in: wp.array2d(dtype=wp.vec3),
  xmat_in: wp.array2d(dtype=wp.mat33),
  # In (contact), in/out (contact_prev, apex, swing_time), out (the rest):
  feet: FeetState,
):
  """Height of the foot frame above the ground below it, apex of the swing, touchdown events, ||^j g_xy|| of each foot."""
  worldid, f = wp.tid()
  body = foot_body[f]
  p = xpos_in[worldid, body]
  h = p[2] - ground_height(ground, p[0], p[1])
  rot = xmat_in[worldid, body]
  # gravity (0, 0, -1) in the foot frame is -R^T e_z = -(R[2, 0], R[2, 1], R[2, 2]).
  tilt = wp.sqrt(rot[2, 0] * rot[2, 0] + rot[2, 1] * rot[2, 1])
  contact = feet.contact[worldid, f]
  prev = feet.contact_prev[worldid, f]
  touchdown = int(0)
  if contact != 0:
    if prev == 0:
      touchdown = 1
      feet.last_apex[worldid, f] = feet.apex[worldid, f]
    feet.apex[worldid, f] = h
    feet.swing_time[worldid, f] = 0.0
    feet.contact_prev[worldid, f] = 1
  else:
    feet.apex[worldid, f] = wp.max(feet.apex[worldid, f], h)
    feet.swing_time[worldid, f] = feet.swing_time[worldid, f] + dt
    if prev != SPAWNED:
      feet.contact_prev[worldid, f] = 0
  feet.height[worldid, f] = h
  feet.touchdown[worldid, f] = touchdown
  feet.tilt[worldid, f] = tilt
