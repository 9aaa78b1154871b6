"""Table I constraints as per-world, per-element violations: c > 0 is violated.

`c` has shape (nworld, ncstr) with the element layout of `locomotion_layout`, whose offsets the
kernel takes as arguments (`Layout.offsets`), so the layout is the one place a term is placed. The
base is a free joint (see locomotion.py); feet come from feet.py as (nworld, nfeet) buffers.
"""

import dataclasses

import warp as wp

from catwarp.kernels.ground import Ground, ground_height
from catwarp.kernels.locomotion import base_frame

wp.set_module_options({"enable_backward": False})  # forward only: no adjoint code to compile


@dataclasses.dataclass(frozen=True)
class Term:
  name: str
  size: int
  hard: bool
  late: bool = False  # clearance/tilt: enabled from 20 % and full at 70 % of training


@dataclasses.dataclass(frozen=True)
class Layout:
  """Constraint terms in the order their elements appear along the last axis of `c`."""

  terms: tuple[Term, ...]

  @property
  def size(self) -> int:
    return sum(t.size for t in self.terms)

  def offset(self, name: str) -> int:
    i = 0
    for t in self.terms:
      if t.name == name:
        return i
      i += t.size
    raise KeyError(name)

  def slices(self) -> dict[str, slice]:
    return {t.name: slice(self.offset(t.name), self.offset(t.name) + t.size) for t in self.terms}

  def offsets(self) -> list[int]:
    """The offset of every term, in layout order: the trailing arguments of the kernel that writes c."""
    return [self.offset(t.name) for t in self.terms]


def locomotion_layout(njoint: int, nfeet: int = 2) -> Layout:
  """The G1's Table I terms, the feet's (gait, clearance, tilt) one element per foot. The order of the
  terms is the order of the offset arguments of locomotion_constraint_kernel."""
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


@wp.kernel
def locomotion_constraint_kernel(
  # Model:
  njoint: int,
  nfeet: int,
  phase_offset: wp.array(dtype=float),
  qadr: wp.array(dtype=int),
  dadr: wp.array(dtype=int),
  actid: wp.array(dtype=int),
  q_lower: wp.array(dtype=float),
  q_upper: wp.array(dtype=float),
  tau_lim: wp.array(dtype=float),
  qdot_lim: wp.array(dtype=float),
  action_rate_lim: float,
  action_clip: float,
  dt: float,
  ori_lim: float,
  h_min: float,
  tilt_lim: float,
  h_apex_min: wp.array(dtype=float),
  ground: Ground,
  # Data in:
  qpos_in: wp.array2d(dtype=float),
  qvel_in: wp.array2d(dtype=float),
  actuator_force_in: wp.array2d(dtype=float),
  actions_in: wp.array2d(dtype=float),
  last_actions_in: wp.array2d(dtype=float),
  phase_in: wp.array(dtype=float),
  foot_contact_in: wp.array2d(dtype=int),
  foot_touchdown_in: wp.array2d(dtype=int),
  foot_last_apex_in: wp.array2d(dtype=float),
  foot_tilt_in: wp.array2d(dtype=float),
  # Out:
  c_out: wp.array2d(dtype=float),
  # Layout (Layout.offsets of locomotion_layout):
  o_joint_upper: int,
  o_joint_lower: int,
  o_torque: int,
  o_joint_velocity: int,
  o_action_rate: int,
  o_ori: int,
  o_height: int,
  o_gait: int,
  o_clearance: int,
  o_tilt: int,
):
  """Writes c for one world (h_apex_min is (1,), set by the curriculum). Foot f's gait clock is
  phi + 2 pi phase_offset[f]: it should stand while its sine is above 0.1 and swing below -0.1."""
  worldid = wp.tid()
  for k in range(njoint):
    q = qpos_in[worldid, qadr[k]]
    c_out[worldid, o_joint_upper + k] = q - q_upper[k]
    c_out[worldid, o_joint_lower + k] = q_lower[k] - q
    c_out[worldid, o_torque + k] = wp.abs(actuator_force_in[worldid, actid[k]]) - tau_lim[k]
    c_out[worldid, o_joint_velocity + k] = wp.abs(qvel_in[worldid, dadr[k]]) - qdot_lim[k]
    a = wp.clamp(actions_in[worldid, k], -action_clip, action_clip)
    c_out[worldid, o_action_rate + k] = wp.abs((a - last_actions_in[worldid, k]) / dt) - action_rate_lim
  g, v = base_frame(qpos_in, qvel_in, worldid)
  c_out[worldid, o_ori] = wp.sqrt(g[0] * g[0] + g[1] * g[1]) - ori_lim
  c_out[worldid, o_height] = h_min - (
    qpos_in[worldid, 2] - ground_height(ground, qpos_in[worldid, 0], qpos_in[worldid, 1])
  )
  for f in range(nfeet):
    s = wp.sin(2.0 * wp.pi * (phase_in[worldid] + phase_offset[f]))
    contact = foot_contact_in[worldid, f] != 0
    gait = (contact and s > 0.1) or ((not contact) and s < -0.1)
    c_out[worldid, o_gait + f] = float(gait)
    clearance = float(0.0)
    if foot_touchdown_in[worldid, f] != 0:
      clearance = h_apex_min[0] - foot_last_apex_in[worldid, f]
    c_out[worldid, o_clearance + f] = clearance
    tilt = float(0.0)
    if not contact:
      tilt = foot_tilt_in[worldid, f] - tilt_lim
    c_out[worldid, o_tilt + f] = tilt
