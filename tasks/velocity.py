"""Velocity tracking with CaT (paper Sec. IV, Table I) for any legged RobotDescription, on flat ground:
LeggedTask (tasks/legged.py) with a (v_x, v_y, w_z) command, r_vel and the evaluation suite."""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np
import torch
import warp as wp

from catwarp.capabilities import Commanded, FixableCommands, HasSignals, HasSuite
from catwarp.config import require
from catwarp.env import Metric, TaskBuffers
from catwarp.kernels import locomotion as loco_k
from catwarp.kernels.layout import layout_of
from catwarp.robots.description import RobotDescription
from catwarp.tasks.legged import (  # noqa: F401  (PAPER_H1_LIMITS: re-exported)
  PAPER_H1_LIMITS,
  LeggedTask,
  LocomotionConfig,
)


@dataclasses.dataclass
class VelocityConfig(LocomotionConfig):
  """Velocity tracking (Table I): the commands and r_vel, on top of LocomotionConfig."""

  SECTION: ClassVar[str] = "velocity"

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
  actor_lin_vel: bool = False
  """Give the actor the base's linear velocity in its frame (block `lin_vel`, 3, after the command).
  Beyond the paper, whose actor does not observe it (Table II gives it to the critic only): a blind
  actor judges its speed from its legs, and on rough terrain that estimate follows gravity (a
  g1-rough policy walked 0.17 m/s too slow up level-5 stairs and 0.13 m/s too fast down them at
  0.6 m/s; bench/results/cpu_20261225_bias). On hardware this input needs a state estimator; a
  terrain task noises it by --observation.lin-vel-noise."""

  def validate(self) -> None:
    super().validate()
    lo, hi = np.asarray(self.command_lo), np.asarray(self.command_hi)
    ok = lo.shape == (3,) and hi.shape == (3,) and bool(np.all(lo <= hi))
    require(
      ok,
      "velocity",
      "command_lo",
      "must be 3 values <= --velocity.command-hi elementwise",
      (self.command_lo, self.command_hi),
    )
    require(self.resample_s > 0, "velocity", "resample_s", "must be > 0", self.resample_s)
    require(self.small_command >= 0, "velocity", "small_command", "must be >= 0", self.small_command)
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


class VelocityTask(LeggedTask, Commanded, HasSuite, HasSignals):
  """Velocity tracking for a legged robot: LeggedTask plus the command, r_vel and the suite. Its
  commands can be fixed, its suite is catwarp/suite.py's and the viewer plots its command beside the
  base's velocity (catwarp/capabilities.py)."""

  metrics = (  # one column each of io.metrics, placed by metrics_layout()
    Metric("track_lin", "track", "linear tracking term of r_vel exp(-||v^des_xy - v_xy|| / 0.25)"),
    Metric("track_err", "err", "linear velocity error ||v^des_xy - v_xy|| in m/s"),
  )

  def __init__(
    self, description: RobotDescription, cfg: VelocityConfig | None = None, robot=None, name: str = "velocity"
  ):
    """`description` the robot, `robot` its SimOptions (None: the defaults), `name` the registry's."""
    super().__init__(description, cfg or VelocityConfig(), robot, name)
    extra = (("lin_vel", 3),) if self.cfg.actor_lin_vel else ()  # beyond the paper: the actor sees v_base
    self.obs_layout = self.proprio_layout + layout_of(("command", 3), *extra)

  def mirror_blocks(self, mjm) -> dict:
    from catwarp.symmetry import VECTOR, same

    blocks = {**super().mirror_blocks(mjm), "command": same("command", (1.0, -1.0, -1.0))}  # v_x, v_y, w_z
    if self.cfg.actor_lin_vel:
      blocks["lin_vel"] = same("lin_vel", VECTOR)  # a polar vector in the base frame, as gravity
    return blocks

  def setup(self, io: TaskBuffers) -> None:
    super().setup(io)
    n = io.nworld
    self.command = wp.zeros((n, 3), dtype=float)
    self.command_fixed_on = wp.zeros(1, dtype=int)  # read by the captured graph: set in place
    self.command_fixed = wp.zeros((n, 3), dtype=float)
    self.r_vel = wp.zeros(n, dtype=float)
    self.command_offsets = self.obs_layout.offsets(loco_k.CommandOffsets, partial=True)
    self.lin_vel_offsets = (
      self.obs_layout.offsets(loco_k.LinVelOffsets, partial=True) if self.cfg.actor_lin_vel else None
    )
    self.tracking_columns = self.metrics_layout().offsets(loco_k.TrackingMetrics, partial=True)
    self.resample_steps = max(1, int(round(self.cfg.resample_s / io.policy_dt)))

  def reward(self, io: TaskBuffers) -> None:
    c, d = self.cfg, io.d
    wp.launch(
      loco_k.reward_kernel,
      io.nworld,
      inputs=[
        self.joint_params, c.w_vel, c.w_tau, d.qpos, d.qvel, d.actuator_force, self.command, self.r_vel, self.r_tau,
        io.reward, self.tracking_columns, io.metrics,
      ],
    )  # fmt: skip

  def write_observation(self, io: TaskBuffers, only_reset: bool, out: wp.array) -> None:
    """The actor's observation into out[:, :num_obs]: the proprioceptive blocks, then the command (and
    the base's velocity with --velocity.actor-lin-vel)."""
    super().write_observation(io, only_reset, out)
    wp.launch(
      loco_k.command_observation_kernel,
      io.nworld,
      inputs=[int(only_reset), self.command, io.done, self.command_offsets, out],
    )
    if self.lin_vel_offsets is not None:
      d = io.d
      wp.launch(
        loco_k.lin_vel_observation_kernel,
        io.nworld,
        inputs=[int(only_reset), d.qpos, d.qvel, io.done, self.lin_vel_offsets, out],
      )

  def reset(self, io: TaskBuffers, mask: wp.array) -> None:
    super().reset(io, mask)
    c = self.cfg
    wp.launch(
      loco_k.command_kernel,
      io.nworld,
      inputs=[
        io.seed, self.resample_steps, wp.vec3(*c.command_lo), wp.vec3(*c.command_hi), c.small_command,
        c.single_axis_fraction, self.command_fixed_on, self.command_fixed, io.step_counter, io.episode_step, mask, self.command,
      ],
    )  # fmt: skip

  def set_commands(self, io: TaskBuffers, commands: np.ndarray | None, now: bool = False) -> None:
    """Give world i the fixed command commands[i] (nworld, 3) from the next reset on, in place of
    sampled ones (the evaluation suite's grid), and with `now` from this step on (the viewer's
    sliders); None goes back to sampling."""
    with io.scoped():
      if commands is not None:
        commands = np.asarray(commands, np.float32)
        if commands.shape != (io.nworld, 3):
          raise ValueError(f"set_commands needs ({io.nworld}, 3) commands, got {commands.shape}")
        self.command_fixed.assign(commands)
        if now:
          wp.copy(self.command, self.command_fixed)
      self.command_fixed_on.fill_(int(commands is not None))

  def commands(self) -> np.ndarray:
    """(nworld, 3) the commands tracked now."""
    return self.command.numpy()

  def viewer_signals(self) -> tuple:
    from catwarp.readouts import Signal

    return tuple(
      Signal(name, "tracking", doc)
      for axis, unit in (("v_x", "m/s"), ("v_y", "m/s"), ("w_z", "rad/s"))
      for name, doc in ((f"{axis} cmd", f"commanded {axis}, {unit}, base frame"), (axis, f"the base's {axis}, {unit}"))
    ) + (
      Signal("w_vel r_vel", "reward", "r_vel of Table I, weighted"),
      Signal("w_tau r_tau", "reward", "r_tau, weighted"),
    )

  def read_signals(self, env) -> np.ndarray:
    from catwarp.suite import base_velocity

    v, w_z = base_velocity(wp.to_torch(env.d.qpos), wp.to_torch(env.d.qvel))
    cmd = wp.to_torch(self.command)
    cols = [x for k, m in enumerate((v[:, 0], v[:, 1], w_z)) for x in (cmd[:, k], m)]
    cols += [self.cfg.w_vel * wp.to_torch(self.r_vel), self.cfg.w_tau * wp.to_torch(self.r_tau)]
    return torch.stack(cols, 1).cpu().numpy()

  def command_range(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
    return tuple(self.cfg.command_lo), tuple(self.cfg.command_hi)

  def suite_worlds(self, cfg) -> int:
    from catwarp import suite

    return suite.suite_worlds(cfg, *cfg.grid_range(*self.command_range()))

  def run_suite(self, env, policy, cfg) -> dict:
    from catwarp import suite

    return suite.run_suite(env, policy, cfg)
