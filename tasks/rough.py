"""Velocity tracking on the rough-terrain grid (paper Sec. V-A) for any legged RobotDescription:
VelocityTask's rewards and constraints, measured above the heightfield tiles of catwarp/terrain.py,
with the terrain curriculum of kernels/curriculum.py choosing each world's tile at every reset."""

from __future__ import annotations

import dataclasses
from typing import Literal

import mujoco
import numpy as np
import warp as wp

from catwarp.config import require, require_finite
from catwarp.env import Metric, TaskBuffers
from catwarp.kernels import curriculum as curriculum_k
from catwarp.kernels import pushes as push_k
from catwarp.randomize import FIELDS, RandomizeConfig, randomize
from catwarp.robots.description import RobotDescription
from catwarp.tasks.velocity import VelocityConfig, VelocitySections, VelocityTask
from catwarp.terrain import TerrainConfig, TerrainGrid


@dataclasses.dataclass
class CurriculumConfig:
  """How worlds move between the terrain's levels (rows) at each reset."""

  max_init_level: int = 4
  """Worlds start on a level drawn uniformly from 0 to this (capped at the last level)."""
  promote_fraction: float = 0.5
  """A world that ended farther than this x the tile size from its spawn point moves up a level."""
  demote_fraction: float = 0.5
  """A world that covered less than this x its commanded distance moves down a level."""

  def validate(self) -> None:
    require_finite(self, "curriculum")
    require(self.max_init_level >= 0, "curriculum", "max_init_level", "must be >= 0", self.max_init_level)
    for name in ("promote_fraction", "demote_fraction"):
      require(0 <= getattr(self, name) <= 10, "curriculum", name, "must lie in [0, 10]", getattr(self, name))


@dataclasses.dataclass
class PushConfig:
  """Horizontal kicks during training (kernels/pushes.py)."""

  mode: Literal["off", "schedule", "bernoulli"] = "bernoulli"
  """'schedule' kicks every world every interval_s of its episode; 'bernoulli' kicks each world at
  each step with probability policy_dt / interval_s (the same mean rate); 'off' never."""
  interval_s: float = 8.0
  """Mean seconds between two kicks of a world."""
  strength: float = 0.5
  """Largest kick, m/s (each is uniform in [0, strength], in a random horizontal direction)."""

  def validate(self) -> None:
    require_finite(self, "pushes")
    require(self.mode in push_k.MODES, "pushes", "mode", f"must be one of {', '.join(push_k.MODES)}", self.mode)
    require(self.interval_s > 0, "pushes", "interval_s", "must be > 0", self.interval_s)
    require(0 <= self.strength <= 10, "pushes", "strength", "must lie in [0, 10] m/s", self.strength)


@dataclasses.dataclass
class RoughSections(VelocitySections):
  """The option sections of a rough-terrain velocity task; a robot's task adds `robot`."""

  terrain: TerrainConfig = dataclasses.field(default_factory=TerrainConfig)
  """The grid of heightfield tiles (kinds x difficulty levels)."""
  curriculum: CurriculumConfig = dataclasses.field(default_factory=CurriculumConfig)
  """The terrain curriculum."""
  pushes: PushConfig = dataclasses.field(default_factory=PushConfig)
  """Kicks during training."""
  randomize: RandomizeConfig = dataclasses.field(default_factory=RandomizeConfig)
  """Per-world masses, friction and actuator gains."""


class RoughVelocityTask(VelocityTask):
  """VelocityTask on the terrain grid: the robot's spec without its floor plus the tiles, the
  ground query over them, the curriculum in reset, pushes after each step and per-world physical
  parameters (catwarp/randomize.py). Adds the metrics terrain_level and push_rate."""

  batched_fields = FIELDS
  warp_modules = VelocityTask.warp_modules + ("catwarp.kernels.curriculum", "catwarp.kernels.pushes")
  metrics = VelocityTask.metrics + (
    Metric("terrain_level", "lvl", "mean terrain level of the worlds (0: easiest)"),
    Metric("push_rate", "push", "share of world-steps that got a kick"),
  )
  nconmax = 64  # a sphere on a heightfield makes several contacts (one per prism it touches)
  njmax = 256

  def __init__(
    self,
    description: RobotDescription,
    cfg: VelocityConfig | None = None,
    robot=None,
    terrain: TerrainConfig | None = None,
    curriculum: CurriculumConfig | None = None,
    pushes: PushConfig | None = None,
    randomization: RandomizeConfig | None = None,
    name: str = "rough",
  ):
    super().__init__(description, cfg, robot, name)
    self.curriculum = curriculum or CurriculumConfig()
    self.pushes = pushes or PushConfig()
    self.randomization = randomization or RandomizeConfig()
    for part in (self.curriculum, self.pushes, self.randomization):
      part.validate()
    self.grid = TerrainGrid(terrain or TerrainConfig())

  def build_model(self) -> mujoco.MjModel:
    """The robot without its floor, the tiles and their border; the tiles' heights written in."""
    spec = self.description.build_spec(dataclasses.replace(self.robot, floor=False))
    self.grid.add_to_spec(spec)
    mjm = spec.compile()
    self.grid.fill(mjm)
    return mjm

  def setup(self, io: TaskBuffers) -> None:
    super().setup(io)
    g, n = self.grid, io.nworld
    self.ground = g.ground(io.m.hfield_data)
    self.tile_centre = wp.array(g.tile_centres(), dtype=wp.vec2)
    self.world_kind = wp.array(np.arange(n, dtype=np.int32) % g.ncol, dtype=int)
    top = min(self.curriculum.max_init_level, g.nrow - 1)
    levels = np.random.default_rng(io.seed).integers(0, top + 1, size=n).astype(np.int32)
    self.level = wp.array(levels, dtype=int)
    self.walk_steps = wp.zeros(n, dtype=int)
    self.level_metric = len(VelocityTask.metrics)  # the metrics columns of terrain_level and push_rate
    self.push_interval = max(1, round(self.pushes.interval_s / io.policy_dt))
    self.rerandomize(io, io.seed)

  def rerandomize(self, io: TaskBuffers, seed: int) -> dict:
    """New per-world parameters, written in place (the captured step stays valid): see randomize()."""
    base = io.mjm.body(self.description.base_body).id
    with io.scoped():
      self.parameters = randomize(self.randomization, io.mjm, io.m, io.d, base, seed)
    return self.parameters

  def evaluate(self, io: TaskBuffers) -> None:
    super().evaluate(io)
    wp.launch(
      curriculum_k.walk_clock_kernel, io.nworld, inputs=[self.level_metric, self.level, self.walk_steps, io.metrics]
    )
    p = self.pushes
    wp.launch(
      push_k.push_kernel,
      io.nworld,
      inputs=[
        push_k.MODES.index(p.mode), self.push_interval, p.strength, io.seed, self.level_metric + 1, io.step_counter,
        io.episode_step, io.d.qvel, io.metrics,
      ],
    )  # fmt: skip

  def reset(self, io: TaskBuffers, mask: wp.array) -> None:
    c, g = self.curriculum, self.grid
    wp.launch(
      curriculum_k.terrain_curriculum_kernel,
      io.nworld,
      inputs=[
        io.seed, g.nrow, g.ncol, g.cfg.tile_size, g.cfg.platform, io.policy_dt, c.promote_fraction, c.demote_fraction,
        self.tile_centre, self.world_kind, io.d.qpos, self.command, io.step_counter, mask, self.walk_steps, self.level,
        self.spawn_origin,
      ],
    )  # fmt: skip
    super().reset(io, mask)  # the robot on its new spawn origin, at the keyframe height above the tile

  def level_counts(self) -> np.ndarray:
    """(nrow,) worlds per terrain level now (host; synchronises)."""
    return np.bincount(self.level.numpy(), minlength=self.grid.nrow)
