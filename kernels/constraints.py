"""Table I constraints as per-world, per-element violations: c > 0 is violated.

`c` has shape (nworld, ncstr) with the element layout of `locomotion_layout`; the kernel reads where
each term starts from a ConstraintOffsets that `Layout.offsets` fills from that layout, so the
layout is the one place a term is placed. A new term is a `Term` in `locomotion_layout`, a field of
ConstraintOffsets (and of ConstraintLimits for its limit) and its lines in the kernel body
(docs/extending.md). The base is a free joint (see locomotion.py); feet come from feet.py.
"""

import warp as wp

from catwarp.kernels.feet import FeetState
from catwarp.kernels.ground import Ground, ground_height
from catwarp.kernels.layout import Layout, Term
from catwarp.kernels.locomotion import Gait, PolicyJoints, base_frame

wp.set_module_options({"enable_backward": False})  # forward only: no adjoint code to compile

__all__ = [
  "ConstraintLimits",
  "ConstraintOffsets",
  "Layout",
  "Term",
  "locomotion_constraint_kernel",
  "locomotion_layout",
]


def locomotion_layout(njoint: int, nfeet: int = 2) -> Layout:
  """The G1's Table I terms, the feet's (gait, clearance, tilt) one element per foot."""
  return Layout(
    (
      Term("joint_upper", njoint, hard=True),
      Term("joint_lower", njoint, hard=True),
      Term("torque", njoint, hard=False),
      Term("joint_velocity", njoint, hard=False),
      Term("action_rate", njoint, hard=False),
      Term("ori", 1, hard=False),
      Term("height", 1, hard=False),
      Term("gait", nfeet, hard=False),
      Term("clearance", nfeet, hard=False, late=True),
      Term("tilt", nfeet, hard=False, late=True),
    )
  )


@wp.struct
class ConstraintOffsets:
  """Where each term of locomotion_layout starts in c (Layout.offsets fills it)."""

  joint_upper: int
  joint_lower: int
  torque: int
  joint_velocity: int
  action_rate: int
  ori: int
  height: int
  gait: int
  clearance: int
  tilt: int


@wp.struct
class ConstraintLimits:
  """The task's limits (Table I) and the policy step they are judged at."""

  action_rate: float  # qdot^{des,lim} on |a_t - a_{t-1}| / dt, rad/s
  action_clip: float  # actions are clipped to +-this before use
  dt: float  # the policy step, s
  ori: float  # on ||^w g_xy|| of the base
  h_min: float  # minimum base height above the ground, m
  tilt: float  # on ||^j g_xy|| of a swinging foot
  h_apex_min: wp.array(dtype=float)  # (1,) the swing apex minimum, m: set in place by the curriculum


@wp.kernel
def locomotion_constraint_kernel(
  # Model:
  joints: PolicyJoints,
  gait: Gait,
  lim: ConstraintLimits,
  ground: Ground,
  # Data in:
  qpos_in: wp.array2d(dtype=float),
  qvel_in: wp.array2d(dtype=float),
  actuator_force_in: wp.array2d(dtype=float),
  actions_in: wp.array2d(dtype=float),
  last_actions_in: wp.array2d(dtype=float),
  phase_in: wp.array(dtype=float),
  feet: FeetState,
  # Out:
  o: ConstraintOffsets,
  c_out: wp.array2d(dtype=float),
):
  """Writes c for one world. Foot f's gait clock is phi + 2 pi phase_offset[f]: it should swing while
  its sine is above 0.1 and stand while it is below -0.1."""
  worldid = wp.tid()
  for k in range(joints.n):
    q = qpos_in[worldid, joints.qadr[k]]
    c_out[worldid, o.joint_upper + k] = q - joints.q_upper[k]
    c_out[worldid, o.joint_lower + k] = joints.q_lower[k] - q
    c_out[worldid, o.torque + k] = wp.abs(actuator_force_in[worldid, joints.actid[k]]) - joints.tau_lim[k]
    c_out[worldid, o.joint_velocity + k] = wp.abs(qvel_in[worldid, joints.dadr[k]]) - joints.qdot_lim[k]
    a = wp.clamp(actions_in[worldid, k], -lim.action_clip, lim.action_clip)
    c_out[worldid, o.action_rate + k] = wp.abs((a - last_actions_in[worldid, k]) / lim.dt) - lim.action_rate
  g, v = base_frame(qpos_in, qvel_in, worldid)
  c_out[worldid, o.ori] = wp.sqrt(g[0] * g[0] + g[1] * g[1]) - lim.ori
  c_out[worldid, o.height] = lim.h_min - (
    qpos_in[worldid, 2] - ground_height(ground, qpos_in[worldid, 0], qpos_in[worldid, 1])
  )
  for f in range(gait.nfeet):
    s = wp.sin(2.0 * wp.pi * (phase_in[worldid] + gait.phase_offset[f]))
    contact = feet.contact[worldid, f] != 0
    wrong = (contact and s > 0.1) or ((not contact) and s < -0.1)
    c_out[worldid, o.gait + f] = float(wrong)
    clearance = float(0.0)
    if feet.touchdown[worldid, f] != 0:
      clearance = lim.h_apex_min[0] - feet.last_apex[worldid, f]
    c_out[worldid, o.clearance + f] = clearance
    tilt = float(0.0)
    if not contact:
      tilt = feet.tilt[worldid, f] - lim.tilt
    c_out[worldid, o.tilt + f] = tilt
