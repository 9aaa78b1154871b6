"""g1-box: the Unitree G1 carries a box from one pillar to another (paper Sec. VI, Table III).

The H1 of the paper adds each arm's shoulder yaw and elbow to its 10 leg actions (14 in all). On
the G1, in the holding pose, the shoulder yaw turns the forearm about itself (the hands move 4.5 cm
apart over 1.2 rad) while the shoulder roll opens and closes the arms (37 cm over 0.5 rad): the G1's
arm actions are the shoulder roll and the elbow of each arm, 16 actions with its 12 leg joints. The
waist, shoulder pitch and yaw and wrists hold the holding pose.
"""

from __future__ import annotations

import dataclasses

from catwarp.env import TaskEntry
from catwarp.robots.g1 import G1, G1Options
from catwarp.tasks.box import Arms, BoxConfig, BoxTask
from catwarp.tasks.legged import LocomotionConfig

G1_ARMS = Arms(
  joints=("left_shoulder_roll_joint", "left_elbow_joint", "right_shoulder_roll_joint", "right_elbow_joint"),
  # arms forward, forearms level at the box's height, rubber hands 1.3 cm clear of a 19 cm box
  hold_pose=(
    ("left_shoulder_pitch_joint", -0.7), ("right_shoulder_pitch_joint", -0.7),
    ("left_shoulder_roll_joint", 0.02), ("right_shoulder_roll_joint", -0.02),
    ("left_shoulder_yaw_joint", 0.0), ("right_shoulder_yaw_joint", 0.0),
    ("left_elbow_joint", 1.5), ("right_elbow_joint", 1.5),
  ),
  # q_B->T: the arms spread (hands about 43 cm apart) to let go at the target
  drop_pose=(
    ("left_shoulder_roll_joint", 0.25), ("right_shoulder_roll_joint", -0.25),
    ("left_elbow_joint", 1.5), ("right_elbow_joint", 1.5),
  ),
  hand_bodies=("left_wrist_yaw_link", "right_wrist_yaw_link"),
  hand_geoms=("left_wrist_yaw_link_collider_1", "right_wrist_yaw_link_collider_1"),  # the rubber hands
)  # fmt: skip


def g1_box_locomotion() -> LocomotionConfig:
  """Table I's limits for the G1 (LocomotionConfig's defaults), with less joint noise at a reset: the
  hands start 1.3 cm from the box."""
  return LocomotionConfig(joint_noise=0.03)


@dataclasses.dataclass
class G1BoxConfig:
  """The option sections of the g1-box task."""

  locomotion: LocomotionConfig = dataclasses.field(default_factory=g1_box_locomotion)
  """Actions, gait, Table I's limits, falls and resets."""
  box: BoxConfig = dataclasses.field(default_factory=BoxConfig)
  """The box, the pillars and Table III's scales and weights."""
  robot: G1Options = dataclasses.field(default_factory=G1Options)
  """Simulation options of the G1 model."""


G1_BOX = TaskEntry(
  "g1-box",
  G1BoxConfig,
  lambda c: BoxTask(G1, G1_ARMS, c.locomotion, c.box, robot=c.robot, name="g1-box"),
  "G1 carries a box from one pillar to another behind it with CaT (paper Sec. VI, Table III).",
)
