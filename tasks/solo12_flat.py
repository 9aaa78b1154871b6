"""solo12-flat: velocity tracking of the ODRI Solo-12 on flat ground with CaT, trotting.

The velocity task with CaT's Solo-12 settings where they transfer (Chane-Sane et al., "CaT:
Constraints as Terminations for Legged Locomotion", 2024, and its public flat-ground config):

| CaT Solo-12 constraint | here |
|---|---|
| joint torque 3 N m (soft) | torque: 0.75 x the 4 N m actuator limit = 3 N m |
| joint velocity 16 rad/s (soft) | joint_velocity: 16 rad/s |
| action rate 80 rad/s (soft) | action_rate: 80 rad/s |
| front HFE within 1.3 rad (hard) | joint_upper / joint_lower: +-1.3 rad for FL_HFE and FR_HFE (the URDF's other limits, +-10 rad, never bind) |
| base orientation 0.1 (soft) | ori: 0.1 |
| foot air time >= 0.25 s and two feet in contact (soft) | gait: a trot clock of period 0.5 s (diagonal pairs half a stride apart), each foot in contact in its stance half and in the air in its swing half |
| upside down, base and knee contact (hard, terminations) | ends the episode: base tilted past 90 degrees or below 0.1 m |
| joint acceleration, foot contact force, HAA position, no-move | not used |

Added for a trot on MuJoCo's point feet: base height >= 0.15 m (soft; it stands at ~0.27 m) and
a swing apex of the foot's centre >= 0.03 -> 0.05 m (soft, ramped in late like the G1's clearance);
the foot-tilt term is off (a ball has no sole). Commands as CaT's: v_x in [-0.3, 1.0] m/s, v_y in
[-0.7, 0.7] m/s, w_z in [-0.78, 0.78] rad/s; action scale 0.5; the reward is CaT's tracking terms
alone (no torque term).
"""

from __future__ import annotations

import dataclasses

from catwarp.env import TaskEntry
from catwarp.robots.solo12 import SOLO12
from catwarp.robots.spec import SimOptions
from catwarp.tasks.velocity import VelocityConfig, VelocitySections, VelocityTask


def solo12_velocity() -> VelocityConfig:
  return VelocityConfig(
    action_scale=0.5, gait_period_s=0.5, command_lo=(-0.3, -0.7, -0.78), command_hi=(1.0, 0.7, 0.78), w_tau=0.0,
    torque_fraction=0.75, joint_velocity_fraction=1.0, action_rate_lim=80.0, ori_lim=0.1, h_min=0.15,
    h_apex_min_start=0.03, h_apex_min_end=0.05, tilt_lim=2.0, fall_height=0.1, fall_gravity_z=0.0,
  )  # fmt: skip


@dataclasses.dataclass
class Solo12FlatConfig(VelocitySections):
  """The option sections of the solo12-flat task."""

  velocity: VelocityConfig = dataclasses.field(default_factory=solo12_velocity)
  """Commands, rewards and constraints of velocity tracking (CaT's Solo-12 values, see the module)."""
  robot: SimOptions = dataclasses.field(default_factory=SimOptions)
  """Simulation options of the Solo-12 model (physics timestep, solver iterations, ...)."""


SOLO12_FLAT = TaskEntry(
  "solo12-flat",
  Solo12FlatConfig,
  lambda c: VelocityTask(SOLO12, c.velocity, robot=c.robot, name="solo12-flat"),
  "Solo-12 velocity tracking on flat ground with CaT's constraints and a trot (CaT's original robot).",
)
