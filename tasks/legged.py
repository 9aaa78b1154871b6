"""What every legged task shares (paper Sec. IV, Table I) for any RobotDescription: the robot, its
PD actions, the gait clocks, the feet, the Table I constraints, falls and resets. VelocityTask
(velocity tracking) and the box transport add their commands or goals and rewards on top.

LocomotionConfig's defaults are the G1's limits: torque and joint velocity as stated fractions of
its URDF's, the geometric ones scaled from the H1's Table I by the ratio of standing pelvis heights,
G1 0.78 m / H1 1.04 m = 0.75. `PAPER_H1_LIMITS` keeps the paper's values for reference and for an
H1-sized robot; another robot's task file sets its own (tasks/solo12_flat.py).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import mujoco
import numpy as np
import warp as wp

from catwarp.capabilities import Mirrored
from catwarp.cat import late_ramp
from catwarp.config import require, require_finite
from catwarp.env import Metric, TaskBuffers
from catwarp.kernels import constraints as cstr_k
from catwarp.kernels import feet as feet_k
from catwarp.kernels import ground as ground_k
from catwarp.kernels import locomotion as loco_k
from catwarp.kernels.layout import Layout, layout_of, make_struct
from catwarp.robots.description import RobotDescription

# Table I for the H1 (leg / ankle / arm where three values are given).
PAPER_H1_LIMITS = {
  "torque_nm": (150.0, 40.0, 50.0),
  "joint_velocity_rad_s": (16.0, 5.0, 5.0),
  "action_rate_rad_s": 80.0,
  "ori_lim": 0.07,
  "h_min_m": 0.8,
  "h_apex_min_m": (0.10, 0.25),
  "tilt_lim": 0.07,
}


@dataclasses.dataclass
class LocomotionConfig:
  """A legged robot's actions, gait, Table I limits, falls and resets (the G1's by default)."""

  SECTION: ClassVar[str] = "locomotion"
  """The option section these are read from (its errors name --SECTION.*)."""

  action_scale: float = 0.25
  """alpha of Eq. 4: PD target q_0 + alpha * a (rad per unit action)."""
  action_clip: float = 5.0
  """Actions are clipped to [-action_clip, action_clip] before use."""
  gait_period_s: float = 0.8
  """Period of the central phase phi that drives c_gait (one stride)."""
  w_tau: float = -0.0015
  """Weight of r_tau = ||tau||_2 (about 0.1 at a stance torque of ~70 N m: an order below r_vel)."""
  torque_fraction: float = 0.9
  """tau^lim = this x the URDF effort limit (the actuators saturate at the full limit)."""
  joint_velocity_fraction: float = 0.7
  """qdot^lim = this x the URDF velocity limit (Table I's H1 values are ~0.55-0.7 of the H1's)."""
  action_rate_lim: float = 80.0
  """qdot^{des,lim}: limit on |a_t - a_{t-1}| / dt, rad/s (Table I)."""
  ori_lim: float = 0.07
  """ori^lim on ||^w g_xy|| (Table I)."""
  h_min: float = 0.6
  """Minimum pelvis height, m (Table I's 0.8 m x 0.75)."""
  h_apex_min_start: float = 0.075
  """Foot-frame swing apex minimum when the clearance ramp starts, m (Table I's 0.10 m x 0.75)."""
  h_apex_min_end: float = 0.15
  """Final apex minimum, m (Table I's 0.25 m x 0.75 = 0.19; 0.15 keeps the G1's swing natural at 0.6 m/s)."""
  tilt_lim: float = 0.07
  """tilt^lim on ||^j g_xy|| of a swinging foot (Table I)."""
  fall_height: float = 0.35
  """A pelvis below this height (m) ends the episode."""
  fall_gravity_z: float = -0.5
  """A base tilted so that ^w g_z > this (about 60 degrees) ends the episode."""
  joint_noise: float = 0.1
  """Uniform noise (rad) on the policy's joints at reset."""
  yaw_range: float = 2 * np.pi
  """Range of the random heading at reset, rad."""

  def validate(self) -> None:
    sec = self.SECTION
    require_finite(self, sec)
    for name in ("action_scale", "action_clip", "gait_period_s"):
      require(getattr(self, name) > 0, sec, name, "must be > 0", getattr(self, name))
    for name in ("torque_fraction", "joint_velocity_fraction"):
      require(0 < getattr(self, name) <= 1, sec, name, "must lie in (0, 1]", getattr(self, name))
    for name in ("action_rate_lim", "ori_lim", "h_min", "h_apex_min_start", "h_apex_min_end", "tilt_lim",
                 "fall_height", "joint_noise", "yaw_range"):  # fmt: skip
      require(getattr(self, name) >= 0, sec, name, "must be >= 0", getattr(self, name))
    require(-1 <= self.fall_gravity_z <= 1, sec, "fall_gravity_z", "must lie in [-1, 1]", self.fall_gravity_z)


class LeggedTask(Mirrored):
  """The Task protocol's shared half for a legged robot (a RobotDescription): kernels of
  kernels/feet, locomotion and constraints, one gait clock per foot at the robot's phase offsets.
  A subclass gives `reward(io)` (io.reward, its metrics), its observation blocks after the
  proprioceptive ones (`obs_layout`, `write_observation`), and may extend `layout` (constraints)
  and `reset`."""

  # the static Warp modules one env step loads (kernel builders' modules are made at first use and
  # cannot be compiled ahead); tests/test_env.py checks this list against a step
  warp_modules = (
    "mujoco_warp._src.forward", "mujoco_warp._src.sensor", "mujoco_warp._src.smooth", "mujoco_warp._src.passive",
    "mujoco_warp._src.derivative", "mujoco_warp._src.solver", "mujoco_warp._src.support", "mujoco_warp._src.constraint",
    "catwarp.kernels.mdp", "catwarp.kernels.locomotion", "catwarp.kernels.feet", "catwarp.kernels.constraints",
    "catwarp.kernels.cat",
  )  # fmt: skip
  metrics: tuple[Metric, ...] = ()
  nconmax = 32  # 8 foot spheres, plus colliders of a falling robot
  njmax = 128  # 4 pyramidal rows per contact, plus joint limits

  def __init__(
    self,
    description: RobotDescription,
    cfg: LocomotionConfig,
    robot=None,
    name: str = "legged",
    joints: tuple[str, ...] | None = None,
  ):
    """`description` the robot, `robot` its SimOptions (None: the defaults), `name` the registry's,
    `joints` the policy's joints (None: the description's)."""
    self.description = description
    self.cfg = cfg
    self.cfg.validate()
    self.robot = robot or description.options()
    self.name = name
    self.joints = tuple(joints or description.policy_joints)
    self.nfeet = description.nfeet
    self.num_actions = len(self.joints)
    self.proprio_layout = loco_k.obs_layout(self.num_actions, self.nfeet)
    self.obs_layout = self.proprio_layout
    self.critic_layout: Layout | None = None  # an asymmetric critic's inputs (None: the actor's)
    self.layout = cstr_k.locomotion_layout(self.num_actions, self.nfeet)
    self.action_scale = self.cfg.action_scale
    self.action_clip = self.cfg.action_clip

  @property
  def num_obs(self) -> int:
    return self.obs_layout.size

  @property
  def num_critic_obs(self) -> int:
    return (self.critic_layout or self.obs_layout).size

  def build_model(self) -> mujoco.MjModel:
    return self.description.build_model(self.robot)

  def metrics_layout(self) -> Layout:
    """The columns of io.metrics: one per Metric of self.metrics, in order."""
    return layout_of(*((m.name, 1) for m in self.metrics))

  def mirror_blocks(self, mjm: mujoco.MjModel) -> dict:
    """Each proprioceptive block's mirror image (catwarp.symmetry.BlockMirror): the joints' from the
    robot's other side with their signs, the base's angular velocity (axial) and gravity (polar) in
    the base frame, the feet's clocks swapped. A subclass adds its own blocks'."""
    from catwarp import symmetry

    mirror_name = self.description.mirror_name
    if mirror_name is None:
      raise ValueError(f"robot {self.description.name} declares no mirror (RobotDescription.mirror_name)")
    perm, sign = symmetry.joint_mirror(mjm, self.joints, mirror_name)
    joints = symmetry.BlockMirror("", tuple(int(k) for k in perm), tuple(float(x) for x in sign))
    feet = [self.description.feet.index(mirror_name(f)) for f in self.description.feet]
    clocks = tuple(i for f in feet for i in (2 * f, 2 * f + 1))
    blocks = {name: dataclasses.replace(joints, source=name) for name in ("q", "qdot", "last_action")}
    return {
      **blocks, "ang_vel": symmetry.same("ang_vel", symmetry.AXIAL), "gravity": symmetry.same("gravity", symmetry.VECTOR),
      "phase": symmetry.BlockMirror("phase", clocks, (1.0,) * len(clocks)),
    }  # fmt: skip

  def mirror(self, mjm: mujoco.MjModel):
    from catwarp import symmetry

    obs_perm, obs_sign = symmetry.layout_mirror(self.obs_layout, self.mirror_blocks(mjm))
    act_perm, act_sign = symmetry.joint_mirror(mjm, self.joints, self.description.mirror_name)
    return symmetry.Mirror(obs_perm, obs_sign, act_perm, act_sign)

  def actuator_ids(self, mjm: mujoco.MjModel) -> np.ndarray:
    by_joint = {mjm.joint(int(mjm.actuator_trnid[a, 0])).name: a for a in range(mjm.nu)}
    return np.array([by_joint[j] for j in self.joints])

  # -- Task protocol --------------------------------------------------------------------------------

  def setup(self, io: TaskBuffers) -> None:
    mjm, n, c, nf = io.mjm, io.nworld, self.cfg, self.nfeet
    jids = [mjm.joint(j).id for j in self.joints]
    limits = self.description.joint_limits()
    key = mjm.key_qpos[0]
    f32 = lambda x: wp.array(np.asarray(x, np.float32), dtype=float)  # noqa: E731
    i32 = lambda x: wp.array(np.asarray(x, np.int32), dtype=int)  # noqa: E731
    self.joint_params = make_struct(
      loco_k.PolicyJoints,
      n=self.num_actions,
      qadr=i32([mjm.jnt_qposadr[j] for j in jids]),
      dadr=i32([mjm.jnt_dofadr[j] for j in jids]),
      actid=i32(self.actuator_ids(mjm)),
      q0=f32([key[mjm.jnt_qposadr[j]] for j in jids]),
      q_lower=f32([limits[j].lower for j in self.joints]),
      q_upper=f32([limits[j].upper for j in self.joints]),
      tau_lim=f32([c.torque_fraction * limits[j].effort for j in self.joints]),
      qdot_lim=f32([c.joint_velocity_fraction * limits[j].velocity for j in self.joints]),
    )
    self.key_qpos = f32(key)
    # foot f's geoms: its body's `*_foot_*` spheres (robots/spec.py)
    foot_ids = [mjm.body(b).id for b in self.description.feet]
    geom_foot = np.full(mjm.ngeom, -1, np.int32)
    for g in range(mjm.ngeom):
      if "_foot_" in mjm.geom(g).name and mjm.geom_bodyid[g] in foot_ids:
        geom_foot[g] = foot_ids.index(mjm.geom_bodyid[g])
    if not all((geom_foot == f).any() for f in range(nf)):
      raise ValueError(f"{self.description.name}: every foot body needs a `*_foot_*` geom; found {geom_foot.tolist()}")
    self.geom_foot = i32(geom_foot)
    # the ground: geoms of the world body (the floor plane; terrain later), static in every world
    self.geom_ground = i32(mjm.geom_bodyid == 0)
    self.foot_body = i32(foot_ids)
    self.gait = make_struct(loco_k.Gait, nfeet=nf, phase_offset=f32(self.description.gait_phase_offsets))
    self.ground = ground_k.flat_ground()  # what the heights above ground are measured from
    self.spawn_origin = wp.zeros(n, dtype=wp.vec2)  # (x, y) per world: all at the origin on flat ground
    self.feet = feet_k.feet_state(n, nf)
    self.phase = wp.zeros(n, dtype=float)
    self.r_tau = wp.zeros(n, dtype=float)
    self.limits = make_struct(
      cstr_k.ConstraintLimits,
      action_rate=c.action_rate_lim,
      action_clip=c.action_clip,
      dt=io.policy_dt,
      ori=c.ori_lim,
      h_min=c.h_min,
      tilt=c.tilt_lim,
      h_apex_min=wp.zeros(1, dtype=float),  # set in place by set_progress (the captured step reads it)
    )
    self.proprio_offsets = self.obs_layout.offsets(loco_k.ObsOffsets, partial=True)
    self.constraint_offsets = self.layout.offsets(cstr_k.ConstraintOffsets, partial=True)

  def reward(self, io: TaskBuffers) -> None:
    """io.reward and the task's metrics for this step (the subclass's)."""
    raise NotImplementedError

  def evaluate(self, io: TaskBuffers) -> None:
    n, c, d, feet = io.nworld, self.cfg, io.d, self.feet
    feet.contact.zero_()
    wp.launch(
      feet_k.foot_contact_kernel,
      d.naconmax,
      inputs=[
        self.geom_foot,
        self.geom_ground,
        d.nacon,
        d.contact.geom,
        d.contact.dist,
        d.contact.worldid,
        feet.contact,
      ],
    )
    wp.launch(
      feet_k.foot_state_kernel,
      (n, self.nfeet),
      inputs=[self.foot_body, io.policy_dt, self.ground, d.xpos, d.xmat, feet],
    )
    self.reward(io)
    wp.launch(
      cstr_k.locomotion_constraint_kernel,
      n,
      inputs=[
        self.joint_params, self.gait, self.limits, self.ground, d.qpos, d.qvel, d.actuator_force, io.actions,
        io.last_actions, self.phase, feet, self.constraint_offsets, io.c,
      ],
    )  # fmt: skip
    wp.launch(
      loco_k.termination_kernel, n, inputs=[c.fall_height, c.fall_gravity_z, self.ground, d.qpos, d.qvel, io.terminated]
    )
    wp.launch(loco_k.phase_kernel, n, inputs=[io.policy_dt / c.gait_period_s, self.phase])

  def observe(self, io: TaskBuffers, only_reset: bool) -> None:
    self.write_observation(io, only_reset, io.obs)

  def write_observation(self, io: TaskBuffers, only_reset: bool, out: wp.array) -> None:
    """The proprioceptive blocks of the actor's observation into `out` (obs, or a critic buffer
    whose first columns are the actor's); a subclass adds its own blocks."""
    wp.launch(
      loco_k.observation_kernel,
      io.nworld,
      inputs=[
        self.joint_params, self.gait, int(only_reset), io.d.qpos, io.d.qvel, io.last_actions, self.phase, io.done,
        self.proprio_offsets, out,
      ],
    )  # fmt: skip

  def reset(self, io: TaskBuffers, mask: wp.array) -> None:
    c, d = self.cfg, io.d
    wp.launch(
      loco_k.reset_kernel,
      io.nworld,
      inputs=[
        io.seed, io.mjm.nq, io.mjm.nv, self.joint_params, self.gait, self.key_qpos, c.joint_noise, c.yaw_range,
        self.ground, self.spawn_origin, io.step_counter, mask, d.qpos, d.qvel, self.phase, self.feet,
      ],
    )  # fmt: skip

  def set_progress(self, io: TaskBuffers, progress: float) -> None:
    c = self.cfg
    h = c.h_apex_min_start + late_ramp(io.cat, progress) * (c.h_apex_min_end - c.h_apex_min_start)
    self.limits.h_apex_min.assign(np.array([h], np.float32))
