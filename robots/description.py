"""What a task needs to know about a robot, in one frozen dataclass per robot (robots/g1.py's G1,
robots/solo12.py's SOLO12). Tasks and kernels read these fields; they import no robot module."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import mujoco

from catwarp.robots.urdf import JointLimits


@dataclasses.dataclass(frozen=True)
class RobotDescription:
  name: str
  options: type
  """Its simulation options (a robots.spec.SimOptions): the task's `robot` section."""
  build_model: Callable[[Any], mujoco.MjModel]
  """options -> the compiled model: free base, colliders, foot spheres named `*_foot_*`, PD actuators
  on every hinge and a `stand` keyframe."""
  build_spec: Callable[[Any], mujoco.MjSpec]
  """options -> the same model as an MjSpec, before compilation (a task adds its terrain to it)."""
  joint_limits: Callable[[], dict[str, JointLimits]]
  """Position, effort and velocity limits of every hinge, by joint name."""
  build_visuals: Callable[[], mujoco.MjModel]
  """The robot with its package's visual meshes (geoms in no contact), bodies named and placed as in
  build_model's: what the viewer and the recordings draw."""
  base_body: str
  """The free-floating body whose state the observations and base constraints read."""
  policy_joints: tuple[str, ...]
  """Joints the policy drives, in action order; the other actuators hold the keyframe."""
  feet: tuple[str, ...]
  """Bodies whose geoms are the feet, in the order of every per-foot buffer (nworld, nfeet)."""
  gait_phase_offsets: tuple[float, ...]
  """Per foot, in cycles: foot f's clock is phi + 2 pi offset[f] (a biped's walk: 0, 0.5; a trot:
  diagonal pairs at 0 and 0.5). It stands while sin of its clock is positive."""
  default_pose: tuple[tuple[str, float], ...]
  """Standing joint positions (rad) of the keyframe; joints not listed are at 0."""
  actuator_groups: tuple[tuple[str, tuple[str, ...]], ...]
  """Named groups of joints (Table I's leg / ankle / arm classes, a quadruped's HAA / HFE / KFE)."""
  mirror_name: Callable[[str], str] | None = None
  """The name of a joint's or body's mirror image about the sagittal plane (the one on the other
  side; a name on the midline maps to itself), for the symmetry loss; None: the robot has none."""

  def __post_init__(self):
    if len(self.gait_phase_offsets) != len(self.feet):
      raise ValueError(f"{self.name}: {len(self.feet)} feet but {len(self.gait_phase_offsets)} gait phase offsets")

  @property
  def nfeet(self) -> int:
    return len(self.feet)

  def group_of(self, joint: str) -> str:
    """The actuator group a joint belongs to."""
    for group, joints in self.actuator_groups:
      if joint in joints:
        return group
    raise KeyError(f"{self.name}: joint {joint!r} is in no actuator group")
