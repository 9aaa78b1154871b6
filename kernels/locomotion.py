"""Velocity-tracking kernels (paper Sec. IV-B, IV-C, Table I) on MuJoCo-Warp state.

The base is a free joint: qpos[0:3] position, qpos[3:7] quaternion (w, x, y, z), qvel[0:3] world
linear velocity, qvel[3:6] body-frame angular velocity. PolicyJoints addresses the policy's joints
in qpos/qvel and their actuators.

Proprioceptive observation blocks (3 * njoint + 2 * nfeet + 6), placed by `obs_layout` alone:
  q - q_0 (njoint), qdot (njoint), a_{t-1} (njoint), w (3), ^w g (3),
  cos phi_f, sin phi_f per foot (2 nfeet; phi_f = phi + 2 pi phase_offset[f]);
a velocity task adds its command block (v_x^des, v_y^des, w_z^des), written by command_observation_kernel.
"""

import warp as wp

from catwarp.kernels.feet import SPAWNED, FeetState
from catwarp.kernels.ground import Ground, ground_height
from catwarp.kernels.layout import Layout, layout_of
from catwarp.kernels.math import quat_rotate_inv

wp.set_module_options({"enable_backward": False})  # forward only: no adjoint code to compile


def obs_layout(njoint: int, nfeet: int = 2) -> Layout:
  """The proprioceptive blocks of the actor's observation; observation_kernel reads their offsets
  from ObsOffsets."""
  n = njoint
  return layout_of(("q", n), ("qdot", n), ("last_action", n), ("ang_vel", 3), ("gravity", 3), ("phase", 2 * nfeet))


@wp.struct
class ObsOffsets:
  """Where each block of obs_layout starts (Layout.offsets fills it)."""

  q: int
  qdot: int
  last_action: int
  ang_vel: int
  gravity: int
  phase: int


@wp.struct
class CommandOffsets:
  """Where command_observation_kernel writes the velocity command."""

  command: int


@wp.struct
class TrackingMetrics:
  """The columns of the task's metrics (env.metrics) that reward_kernel writes."""

  track_lin: int
  track_err: int


@wp.struct
class PolicyJoints:
  """The policy's njoint joints as the model addresses them; every array is (njoint,), in the
  policy's action order."""

  n: int
  qadr: wp.array(dtype=int)  # address in qpos
  dadr: wp.array(dtype=int)  # address in qvel
  actid: wp.array(dtype=int)  # the joint's actuator
  q0: wp.array(dtype=float)  # the keyframe's angle, rad
  q_lower: wp.array(dtype=float)  # the URDF's limits, rad
  q_upper: wp.array(dtype=float)
  tau_lim: wp.array(dtype=float)  # tau^lim, N m
  qdot_lim: wp.array(dtype=float)  # qdot^lim, rad/s


@wp.struct
class Gait:
  """The robot's gait clocks: foot f runs at phi + 2 pi phase_offset[f] (nfeet,)."""

  nfeet: int
  phase_offset: wp.array(dtype=float)


@wp.func
def heading_frame(qw: float, qx: float, qy: float, qz: float):
  """(yaw, cos yaw, sin yaw) of a base orientation quaternion (w, x, y, z): its heading frame's."""
  yaw = wp.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
  return yaw, wp.cos(yaw), wp.sin(yaw)


@wp.func
def base_frame(qpos: wp.array2d(dtype=float), qvel: wp.array2d(dtype=float), worldid: int):
  """(projected gravity ^w g, body-frame linear velocity) of the free base."""
  qw = qpos[worldid, 3]
  qx = qpos[worldid, 4]
  qy = qpos[worldid, 5]
  qz = qpos[worldid, 6]
  g = quat_rotate_inv(qw, qx, qy, qz, wp.vec3(0.0, 0.0, -1.0))
  v = quat_rotate_inv(qw, qx, qy, qz, wp.vec3(qvel[worldid, 0], qvel[worldid, 1], qvel[worldid, 2]))
  return g, v


@wp.kernel
def observation_kernel(
  # Model:
  joints: PolicyJoints,
  gait: Gait,
  only_reset: int,
  # Data in:
  qpos_in: wp.array2d(dtype=float),
  qvel_in: wp.array2d(dtype=float),
  last_actions_in: wp.array2d(dtype=float),
  phase_in: wp.array(dtype=float),
  done_in: wp.array(dtype=int),
  # Out:
  o: ObsOffsets,
  obs_out: wp.array2d(dtype=float),
):
  """The proprioceptive blocks of obs_layout; with only_reset, just reset worlds."""
  worldid = wp.tid()
  if only_reset != 0 and done_in[worldid] == 0:
    return
  for k in range(joints.n):
    obs_out[worldid, o.q + k] = qpos_in[worldid, joints.qadr[k]] - joints.q0[k]
    obs_out[worldid, o.qdot + k] = qvel_in[worldid, joints.dadr[k]]
    obs_out[worldid, o.last_action + k] = last_actions_in[worldid, k]
  g, v = base_frame(qpos_in, qvel_in, worldid)
  for j in range(3):
    obs_out[worldid, o.ang_vel + j] = qvel_in[worldid, 3 + j]
    obs_out[worldid, o.gravity + j] = g[j]
  for f in range(gait.nfeet):
    phi = 2.0 * wp.pi * (phase_in[worldid] + gait.phase_offset[f])
    obs_out[worldid, o.phase + 2 * f] = wp.cos(phi)
    obs_out[worldid, o.phase + 2 * f + 1] = wp.sin(phi)


@wp.kernel
def command_observation_kernel(
  only_reset: int,
  command_in: wp.array2d(dtype=float),
  done_in: wp.array(dtype=int),
  o: CommandOffsets,
  obs_out: wp.array2d(dtype=float),
):
  """The velocity command (v_x, v_y, w_z) into its block; with only_reset, just reset worlds."""
  worldid = wp.tid()
  if only_reset != 0 and done_in[worldid] == 0:
    return
  for j in range(3):
    obs_out[worldid, o.command + j] = command_in[worldid, j]


@wp.struct
class LinVelOffsets:
  """Where lin_vel_observation_kernel writes the base's velocity (--velocity.actor-lin-vel)."""

  lin_vel: int


@wp.kernel
def lin_vel_observation_kernel(
  only_reset: int,
  qpos_in: wp.array2d(dtype=float),
  qvel_in: wp.array2d(dtype=float),
  done_in: wp.array(dtype=int),
  o: LinVelOffsets,
  obs_out: wp.array2d(dtype=float),
):
  """The base's linear velocity in its frame into its block (beyond the paper, whose actor does not
  observe it); with only_reset, just reset worlds."""
  worldid = wp.tid()
  if only_reset != 0 and done_in[worldid] == 0:
    return
  g, v = base_frame(qpos_in, qvel_in, worldid)
  for j in range(3):
    obs_out[worldid, o.lin_vel + j] = v[j]


@wp.func
def torque_norm(joints: PolicyJoints, actuator_force_in: wp.array2d(dtype=float), worldid: int) -> float:
  """Table I's r_tau: ||tau||_2 over the policy's joints' actuators."""
  tau2 = float(0.0)
  for k in range(joints.n):
    t = actuator_force_in[worldid, joints.actid[k]]
    tau2 += t * t
  return wp.sqrt(tau2)


@wp.kernel
def reward_kernel(
  # Model:
  joints: PolicyJoints,
  w_vel: float,
  w_tau: float,
  # Data in:
  qpos_in: wp.array2d(dtype=float),
  qvel_in: wp.array2d(dtype=float),
  actuator_force_in: wp.array2d(dtype=float),
  command_in: wp.array2d(dtype=float),
  # Out:
  r_vel_out: wp.array(dtype=float),
  r_tau_out: wp.array(dtype=float),
  reward_out: wp.array(dtype=float),
  m: TrackingMetrics,
  metrics_out: wp.array2d(dtype=float),
):
  """Table I: r_vel = exp(-||v^des_xy - v_xy|| / 0.25) + 0.5 exp(-|w^des_z - w_z| / 0.25), r_tau = ||tau||;
  and the task's metrics (nworld, nmetric) at m's columns: the linear tracking term and ||v^des_xy - v_xy||."""
  worldid = wp.tid()
  g, v = base_frame(qpos_in, qvel_in, worldid)
  ex = command_in[worldid, 0] - v[0]
  ey = command_in[worldid, 1] - v[1]
  err = wp.sqrt(ex * ex + ey * ey)
  lin = wp.exp(-err / 0.25)
  ang = 0.5 * wp.exp(-wp.abs(command_in[worldid, 2] - qvel_in[worldid, 5]) / 0.25)
  r_tau = torque_norm(joints, actuator_force_in, worldid)
  r_vel_out[worldid] = lin + ang
  r_tau_out[worldid] = r_tau
  reward_out[worldid] = w_vel * (lin + ang) + w_tau * r_tau
  metrics_out[worldid, m.track_lin] = lin
  metrics_out[worldid, m.track_err] = err


@wp.kernel
def torque_reward_kernel(
  joints: PolicyJoints,
  w_tau: float,
  actuator_force_in: wp.array2d(dtype=float),
  r_tau_out: wp.array(dtype=float),
  reward_inout: wp.array(dtype=float),
):
  """Table I's r_tau = ||tau|| of the policy's joints, added to the reward with weight w_tau (for
  tasks whose own kernel writes the rest of the reward first)."""
  worldid = wp.tid()
  r_tau = torque_norm(joints, actuator_force_in, worldid)
  r_tau_out[worldid] = r_tau
  reward_inout[worldid] = reward_inout[worldid] + w_tau * r_tau


@wp.kernel
def termination_kernel(
  # Model:
  fall_height: float,
  fall_gravity_z: float,
  ground: Ground,
  # Data in:
  qpos_in: wp.array2d(dtype=float),
  qvel_in: wp.array2d(dtype=float),
  # Out:
  terminated_out: wp.array(dtype=int),
):
  """A fall: base less than fall_height above the ground or tilted so that ^w g_z > fall_gravity_z."""
  worldid = wp.tid()
  g, v = base_frame(qpos_in, qvel_in, worldid)
  h = qpos_in[worldid, 2] - ground_height(ground, qpos_in[worldid, 0], qpos_in[worldid, 1])
  terminated_out[worldid] = int(h < fall_height or g[2] > fall_gravity_z)


@wp.kernel
def command_kernel(
  # Model:
  seed: int,
  resample_steps: int,
  command_lo: wp.vec3,
  command_hi: wp.vec3,
  small_command: float,
  single_axis_fraction: float,
  command_fixed_on: wp.array(dtype=int),
  command_fixed: wp.array2d(dtype=float),
  # Data in:
  step_counter: wp.array(dtype=int),
  episode_step_in: wp.array(dtype=int),
  mask_in: wp.array(dtype=int),
  # Out:
  command_out: wp.array2d(dtype=float),
):
  """Resample (v_x, v_y, w_z) in masked (reset) worlds and every resample_steps of an episode; with
  command_fixed_on[0] != 0 (evaluation) each world gets its own row of command_fixed (nworld, 3).
  A share single_axis_fraction of the samples keeps one component (uniformly chosen), the others
  zeroed, as in the evaluation grid's pure walks and turns (its draws come from a stream of their
  own, so that 0 gives the mixed commands alone, draw for draw)."""
  worldid = wp.tid()
  if mask_in[worldid] == 0 and episode_step_in[worldid] % resample_steps != 0:
    return
  if command_fixed_on[0] != 0:
    for j in range(3):
      command_out[worldid, j] = command_fixed[worldid, j]
    return
  rng = wp.rand_init(seed + 7919 * step_counter[0], 3 * worldid + 1)
  c = wp.vec3()
  for j in range(3):
    c[j] = command_lo[j] + (command_hi[j] - command_lo[j]) * wp.randf(rng)
  single = wp.rand_init(seed + 7919 * step_counter[0] + 104729, 3 * worldid + 1)
  if wp.randf(single) < single_axis_fraction:
    axis = wp.min(int(3.0 * wp.randf(single)), 2)
    for j in range(3):
      if j != axis:
        c[j] = 0.0
  if wp.sqrt(c[0] * c[0] + c[1] * c[1]) < small_command and wp.abs(c[2]) < small_command:
    c = wp.vec3()
  for j in range(3):
    command_out[worldid, j] = c[j]


@wp.kernel
def phase_kernel(phase_step: float, phase_inout: wp.array(dtype=float)):
  """Gait clock phi / 2 pi in [0, 1); foot f runs at phi + 2 pi phase_offset[f] (the robot's gait)."""
  worldid = wp.tid()
  phase_inout[worldid] = wp.mod(phase_inout[worldid] + phase_step, 1.0)


@wp.kernel
def reset_kernel(
  # Model:
  seed: int,
  nq: int,
  nv: int,
  joints: PolicyJoints,
  gait: Gait,
  key_qpos: wp.array(dtype=float),
  joint_noise: float,
  yaw_range: float,
  ground: Ground,
  spawn_origin: wp.array(dtype=wp.vec2),
  # In:
  step_counter: wp.array(dtype=int),
  mask_in: wp.array(dtype=int),
  # Out:
  qpos_out: wp.array2d(dtype=float),
  qvel_out: wp.array2d(dtype=float),
  phase_out: wp.array(dtype=float),
  feet: FeetState,  # contact_prev, apex, last_apex and swing_time
):
  """Reset masked worlds to the standing keyframe with joint noise, a random heading and gait phase,
  the base at the world's spawn origin (x, y) and the keyframe's height above the ground there."""
  worldid = wp.tid()
  if mask_in[worldid] == 0:
    return
  rng = wp.rand_init(seed + 7919 * step_counter[0], 3 * worldid + 2)
  for i in range(nq):
    qpos_out[worldid, i] = key_qpos[i]
  o = spawn_origin[worldid]
  qpos_out[worldid, 0] = key_qpos[0] + o[0]
  qpos_out[worldid, 1] = key_qpos[1] + o[1]
  qpos_out[worldid, 2] = key_qpos[2] + ground_height(ground, o[0] + key_qpos[0], o[1] + key_qpos[1])
  for i in range(nv):
    qvel_out[worldid, i] = 0.0
  for k in range(joints.n):
    qpos_out[worldid, joints.qadr[k]] = key_qpos[joints.qadr[k]] + joint_noise * (2.0 * wp.randf(rng) - 1.0)
  half = 0.5 * yaw_range * (2.0 * wp.randf(rng) - 1.0)
  qpos_out[worldid, 3] = wp.cos(half)
  qpos_out[worldid, 4] = 0.0
  qpos_out[worldid, 5] = 0.0
  qpos_out[worldid, 6] = wp.sin(half)
  phase_out[worldid] = wp.randf(rng)
  for f in range(gait.nfeet):
    feet.contact_prev[worldid, f] = SPAWNED  # the first landing closes no swing (feet.py)
    feet.apex[worldid, f] = 0.0
    feet.last_apex[worldid, f] = 0.0
    feet.swing_time[worldid, f] = 0.0
