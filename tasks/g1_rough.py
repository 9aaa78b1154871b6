"""g1-rough: velocity tracking of the Unitree G1 on the rough-terrain grid with CaT (paper Sec. V-A)."""

from __future__ import annotations

import dataclasses

from catwarp.env import TaskEntry
from catwarp.robots.g1 import G1, G1Options
from catwarp.tasks.rough import RoughSections, RoughVelocityTask


@dataclasses.dataclass
class G1RoughConfig(RoughSections):
  """The option sections of the g1-rough task (VelocityConfig's defaults are the G1's)."""

  robot: G1Options = dataclasses.field(default_factory=lambda: G1Options(iterations=8, arm_contacts=False))
  """Simulation options of the G1 model (its floor plane is left out: the terrain is the ground).
  8 Newton iterations, not 5: feet on heightfield prisms make more contacts, which 5 iterations
  often leave unconverged. No arm colliders: the arms touch the terrain only in falls, and without
  them the broadphase tests 1,718 candidate pairs a world rather than 2,902 and the contact pool is
  32 a world rather than 48 (bench/README.md, "Rough-terrain settings")."""


G1_ROUGH = TaskEntry(
  "g1-rough",
  G1RoughConfig,
  lambda c: RoughVelocityTask(G1, c, name="g1-rough"),
  "G1 velocity tracking on rough terrain (heightfield tiles, terrain curriculum) with CaT (paper Sec. V-A).",
)
