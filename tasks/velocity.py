"""Velocity tracking with CaT (paper Sec. IV, Table I) for any legged RobotDescription, on flat ground.

VelocityConfig's defaults are the G1's limits: torque and joint velocity as stated fractions of its
URDF's, the geometric ones scaled from the H1's Table I by the ratio of standing pelvis heights,
G1 0.78 m / H1 1.04 m = 0.75. `PAPER_H1_LIMITS` keeps the paper's values for reference and for an
H1-sized robot; another robot's task file sets its own (tasks/solo12_flat.py).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import warp as wp

from catwarp.capabilities import Commanded, FixableCommands, HasSuite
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
class VelocityConfig:
  """G1 velocity-tracking task (Table I) on flat ground."""

  action_scale: float = 0.25
  """alpha of Eq. 4: PD target q_0 + alpha * a (rad per unit action)."""
  action_clip: float = 5.0
  """Actions are clipped to [-action_clip, action_clip] before use."""
  gait_period_s: float = 0.8
  """Period of the central phase phi that drives c_gait (one stride)."""
  command_lo: tuple[float, float, float] = (-0.5, -0.3, -0.5)
  """Lower bounds of the (v_x, v_y, w_z) commands, m/s and rad/s in the base frame."""
  command_hi: tuple[float, float, float] = (1.0, 0.3, 0.5)
  """Upper bounds of the commands."""
  small_command: float = 0.1
  """Commands with |v_xy| and |w_z| below this are set to zero (standing)."""
  single_axis_fraction: float = 0.0
  """Share of sampled commands with one non-zero component (v_x, v_y or w_z, chosen uniformly), like
  the evaluation grid's pure walks and turns; the others mix all three."""
  resample_s: float = 10.0
  """Seconds between command resamplings within an episode."""
  w_vel: float = 1.0
  """Weight of r_vel."""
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
  """Uniform noise (rad) on the leg joints at reset."""
  yaw_range: float = 2 * np.pi
  """Range of the random heading at reset, rad."""

  def validate(self) -> None:
    require_finite(self, "velocity")
    lo, hi = np.asarray(self.command_lo), np.asarray(self.command_hi)
    ok = lo.shape == (3,) and hi.shape == (3,) and bool(np.all(lo <= hi))
    require(
      ok,
      "velocity",
      "command_lo",
      "must be 3 values <= --velocity.command-hi elementwise",
      (self.command_lo, self.command_hi),
    )
    for name in ("action_scale", "action_clip", "gait_period_s", "resample_s"):
      require(getattr(self, name) > 0, "velocity", name, "must be > 0", getattr(self, name))
    for name in ("torque_fraction", "joint_velocity_fraction"):
      require(0 < getattr(self, name) <= 1, "velocity", name, "must lie in (0, 1]", getattr(self, name))
    for name in ("small_command", "action_rate_lim", "ori_lim", "h_min", "h_apex_min_start", "h_apex_min_end",
                 "tilt_lim", "fall_height", "joint_noise", "yaw_range"):  # fmt: skip
      require(getattr(self, name) >= 0, "velocity", name, "must be >= 0", getattr(self, name))
    require(-1 <= self.fall_gravity_z <= 1, "velocity", "fall_gravity_z", "must lie in [-1, 1]", self.fall_gravity_z)
    f = self.single_axis_fraction
    require(0 <= f <= 1, "velocity", "single_axis_fraction", "must lie in [0, 1]", f)


@dataclasses.dataclass
class VelocitySections(FixableCommands):
  """The option sections of a velocity-tracking task; a robot's task adds `robot`, its SimOptions."""

  velocity: VelocityConfig = dataclasses.field(default_factory=VelocityConfig)
  """Commands, rewards and constraints of velocity tracking (Table I)."""

  def with_fixed_command(self, command: tuple[float, float, float] | None, resample_s: float | None):
    """For evaluation: track `command` (v_x, v_y, w_z) in every world instead of sampling, and/or
    resample every `resample_s` seconds (None leaves either as trained)."""
    vel = self.velocity
    if command is not None:
      vel = dataclasses.replace(vel, command_lo=tuple(command), command_hi=tuple(command), small_command=0.0)
    if resample_s is not None:
      vel = dataclasses.replace(vel, resample_s=resample_s)
    return dataclasses.replace(self, velocity=vel)


class VelocityTask(Commanded, HasSuite):
  """Task protocol of catwarp.env for a legged robot (a RobotDescription): kernels of kernels/feet,
  locomotion and constraints, with one gait clock per foot at the robot's phase offsets. Its
  commands can be fixed and its suite is catwarp/suite.py's (catwarp/capabilities.py)."""

  # the static Warp modules one env step loads (kernel builders' modules are made at first use and
  # cannot be compiled ahead); tests/test_env.py checks this list against a step
  warp_modules = (
    "mujoco_warp._src.forward", "mujoco_warp._src.sensor", "mujoco_warp._src.smooth", "mujoco_warp._src.passive",
    "mujoco_warp._src.derivative", "mujoco_warp._src.solver", "mujoco_warp._src.support", "mujoco_warp._src.constraint",
    "catwarp.kernels.mdp", "catwarp.kernels.locomotion", "catwarp.kernels.feet", "catwarp.kernels.constraints",
    "catwarp.kernels.cat",
  )  # fmt: skip
  metrics = (  # one column each of io.metrics, placed by metrics_layout()
    Metric("track_lin", "track", "linear tracking term of r_vel exp(-||v^des_xy - v_xy|| / 0.25)"),
    Metric("track_err", "err", "linear velocity error ||v^des_xy - v_xy|| in m/s"),
  )
  nconmax = 32  # 8 foot spheres, plus capsules of a falling robot
  njmax = 128  # 4 pyramidal rows per contact, plus joint limits

  def __init__(
    self, description: RobotDescription, cfg: VelocityConfig | None = None, robot=None, name: str = "velocity"
  ):
    """`description` the robot, `robot` its SimOptions (None: the defaults), `name` the registry's."""
    self.description = description
    self.cfg = cfg or VelocityConfig()
    self.cfg.validate()
    self.robot = robot or description.options()
    self.name = name
    self.joints = description.policy_joints
    self.nfeet = description.nfeet
    self.num_actions = len(self.joints)
    self.obs_layout = loco_k.obs_layout(self.num_actions, self.nfeet)
    self.num_obs = self.obs_layout.size
    self.num_critic_obs = self.num_obs
    self.layout = cstr_k.locomotion_layout(self.num_actions, self.nfeet)
    self.action_scale = self.cfg.action_scale
    self.action_clip = self.cfg.action_clip

  def build_model(self) -> mujoco.MjModel:
    return self.description.build_model(self.robot)

  def metrics_layout(self) -> Layout:
    """The columns of io.metrics: one per Metric of self.metrics, in order."""
    return layout_of(*((m.name, 1) for m in self.metrics))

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
    self.command = wp.zeros((n, 3), dtype=float)
    self.command_fixed_on = wp.zeros(1, dtype=int)  # read by the captured graph: set in place
    self.command_fixed = wp.zeros((n, 3), dtype=float)
    self.r_vel = wp.zeros(n, dtype=float)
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
    self.obs_offsets = self.obs_layout.offsets(loco_k.ObsOffsets)
    self.tracking_columns = self.metrics_layout().offsets(loco_k.TrackingMetrics, partial=True)
    self.constraint_offsets = self.layout.offsets(cstr_k.ConstraintOffsets)
    self.resample_steps = max(1, int(round(c.resample_s / io.policy_dt)))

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
    wp.launch(
      loco_k.reward_kernel,
      n,
      inputs=[
        self.joint_params, c.w_vel, c.w_tau, d.qpos, d.qvel, d.actuator_force, self.command, self.r_vel, self.r_tau,
        io.reward, self.tracking_columns, io.metrics,
      ],
    )  # fmt: skip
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
    """The actor's observation into out[:, :num_obs] (obs, or a larger critic buffer's first columns)."""
    wp.launch(
      loco_k.observation_kernel,
      io.nworld,
      inputs=[
        self.joint_params, self.gait, int(only_reset), io.d.qpos, io.d.qvel, io.last_actions, self.phase, self.command,
        io.done, self.obs_offsets, out,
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
    wp.launch(
      loco_k.command_kernel,
      io.nworld,
      inputs=[
        io.seed, self.resample_steps, wp.vec3(*c.command_lo), wp.vec3(*c.command_hi), c.small_command,
        c.single_axis_fraction, self.command_fixed_on, self.command_fixed, io.step_counter, io.episode_step, mask, self.command,
      ],
    )  # fmt: skip

  def set_commands(self, io: TaskBuffers, commands: np.ndarray | None) -> None:
    """Give world i the fixed command commands[i] (nworld, 3) from the next reset on, in place of
    sampled ones (the evaluation suite's grid); None goes back to sampling."""
    with io.scoped():
      if commands is not None:
        commands = np.asarray(commands, np.float32)
        if commands.shape != (io.nworld, 3):
          raise ValueError(f"set_commands needs ({io.nworld}, 3) commands, got {commands.shape}")
        self.command_fixed.assign(commands)
      self.command_fixed_on.fill_(int(commands is not None))

  def command_range(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
    return tuple(self.cfg.command_lo), tuple(self.cfg.command_hi)

  def suite_worlds(self, cfg) -> int:
    from catwarp import suite

    return suite.suite_worlds(cfg)

  def run_suite(self, env, policy, cfg) -> dict:
    from catwarp import suite

    return suite.run_suite(env, policy, cfg)

  def set_progress(self, io: TaskBuffers, progress: float) -> None:
    c = self.cfg
    h = c.h_apex_min_start + late_ramp(io.cat, progress) * (c.h_apex_min_end - c.h_apex_min_start)
    self.limits.h_apex_min.assign(np.array([h], np.float32))
