"""g1-flat: velocity tracking of the Unitree G1 on flat ground with CaT (paper Sec. IV, Table I)."""

from __future__ import annotations

import dataclasses

from catwarp.env import TaskEntry
from catwarp.robots.g1 import G1, G1Options
from catwarp.tasks.velocity import VelocitySections, VelocityTask


@dataclasses.dataclass
class G1FlatConfig(VelocitySections):
  """The option sections of the g1-flat task (VelocityConfig's defaults are the G1's)."""

  robot: G1Options = dataclasses.field(default_factory=G1Options)
  """Simulation options of the G1 model (physics timestep, solver iterations, ...)."""


G1_FLAT = TaskEntry(
  "g1-flat",
  G1FlatConfig,
  lambda c: VelocityTask(G1, c.velocity, robot=c.robot, name="g1-flat"),
  "G1 velocity tracking on flat ground with CaT (paper Sec. IV, Table I).",
)
