"""ODRI Solo-12 (12 dof quadruped, CaT's original robot) from example-robot-data, built with MjSpec.

The base gets a box collider, the shoulders and upper legs capsules fitted to their meshes, the lower
legs capsules that stop short of the foot, and every foot one sphere fitted to its ball. The URDF's
joint limits are placeholders (+-10 rad, 1000 N m, 1000 rad/s); `LIMITS` holds the values used
instead: CaT's Solo-12 constraint limits (16 rad/s joint velocity, 3 N m torque = 0.75 x the 4 N m
the actuators saturate at, front hip flexion within +-1.3 rad). PD gains and armature as in CaT's
Solo-12 simulation (Kp 4 N m/rad, Kd 0.2 N m s/rad).
"""

from __future__ import annotations

import functools
import pathlib

import mujoco
import numpy as np

from catwarp.robots import spec as robot_spec
from catwarp.robots import urdf as urdf_io
from catwarp.robots.description import RobotDescription
from catwarp.robots.spec import PDGains, SimOptions

URDF = "solo_description/robots/solo12.urdf"
MESH_PREFIX = "package://example-robot-data/robots/solo_description/meshes/"
BASE = "base_link"
LEGS = ("FL", "FR", "HL", "HR")
JOINTS = tuple(f"{leg}_{j}" for leg in LEGS for j in ("HAA", "HFE", "KFE"))
FEET = tuple(f"{leg}_FOOT" for leg in LEGS)

DEFAULT_POSE = {
  **{f"{leg}_HAA": 0.05 if leg in ("FL", "HL") else -0.05 for leg in LEGS},
  **{f"{leg}_HFE": 0.4 for leg in LEGS},
  **{f"{leg}_KFE": -0.8 for leg in LEGS},
}
"""Standing pose (rad): the stance CaT's Solo-12 starts from."""

ACTUATOR_EFFORT = 4.0
"""N m at which the simulated actuators saturate."""
LIMITS = {
  j: urdf_io.JointLimits(
    lower=-1.3 if j in ("FL_HFE", "FR_HFE") else -10.0,
    upper=1.3 if j in ("FL_HFE", "FR_HFE") else 10.0,
    effort=ACTUATOR_EFFORT,
    velocity=16.0,
  )
  for j in JOINTS
}
GAINS = PDGains(kp=4.0, kd=0.2, armature=0.00036207)


def mirror_name(name: str) -> str:
  """Solo-12's left and right legs swapped: FL with FR, HL with HR."""
  for a, b in (("FL", "FR"), ("HL", "HR")):
    if name.startswith(a):
      return b + name[2:]
    if name.startswith(b):
      return a + name[2:]
  return name


def urdf_path() -> pathlib.Path:
  return urdf_io.robot_file(URDF)


def _foot_ball(verts: np.ndarray) -> tuple[np.ndarray, float]:
  """Centre and radius of the ball a foot mesh (k, 3) is: its bounding box's centre and half-extent."""
  lo, hi = verts.min(0), verts.max(0)
  return (lo + hi) / 2, float((hi - lo).max() / 2)


def _add_primitive_colliders(spec: mujoco.MjSpec, with_meshes: mujoco.MjModel, by_name: dict[str, np.ndarray]) -> None:
  """The `primitives` collider set: a box on the base, capsules fitted to the shoulders and upper
  legs, shins that stop short of the feet, one sphere per foot fitted to its ball."""
  bodies = {b.name: b for b in spec.bodies}
  lo, hi = by_name[BASE].min(0), by_name[BASE].max(0)
  bodies[BASE].add_geom(
    name=f"{BASE}_collider", type=mujoco.mjtGeom.mjGEOM_BOX, pos=(lo + hi) / 2, size=(hi - lo) / 2,
    **robot_spec.COLLIDER,
  )  # fmt: skip
  robot_spec.add_capsule_colliders(spec, with_meshes, skip=(BASE, *FEET, *(f"{leg}_LOWER_LEG" for leg in LEGS)))
  for leg in LEGS:
    center, radius = _foot_ball(by_name[f"{leg}_FOOT"])
    robot_spec.add_foot_spheres(bodies[f"{leg}_FOOT"], leg, [center], radius)
    # the shin: a capsule along the lower leg that ends a foot radius above the ball
    foot = spec.body(f"{leg}_FOOT")
    a, b, r = robot_spec.fit_capsule(by_name[f"{leg}_LOWER_LEG"])
    ball = np.asarray(foot.pos) + center
    end, other = (a, b) if np.linalg.norm(a - ball) < np.linalg.norm(b - ball) else (b, a)
    axis = (other - end) / np.linalg.norm(other - end)
    end = ball + axis * (radius + r + 0.005)
    bodies[f"{leg}_LOWER_LEG"].add_geom(
      name=f"{leg}_LOWER_LEG_collider", type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=np.concatenate([end, other]),
      size=[r, 0, 0], **robot_spec.COLLIDER,
    )  # fmt: skip


def build_spec(opts: SimOptions = SimOptions()) -> mujoco.MjSpec:
  """Solo-12 as an MjSpec: free base, colliders (fitted primitives, or with `opts.collision` "meshes"
  the URDF's collision meshes), one sphere per foot, PD actuators, `stand`."""
  path = urdf_path()
  spec = mujoco.MjSpec.from_string(robot_spec.urdf_with_free_base(path, BASE, MESH_PREFIX))
  spec.compiler.discardvisual = False
  spec.compiler.fusestatic = False  # the FOOT links are fixed children: keep them as bodies
  with_meshes = spec.copy().compile()  # a compiled spec deletes geoms 50x slower: strip this one uncompiled
  points = robot_spec.mesh_points_by_body(with_meshes)
  by_name = {with_meshes.body(b).name: v for b, v in points.items()}
  bodies = {b.name: b for b in spec.bodies}
  if opts.collision == "meshes":  # the URDF's collision meshes; the feet keep their spheres
    robot_spec.keep_package_colliders(spec, skip=FEET)
    for leg in LEGS:
      center, radius = _foot_ball(by_name[f"{leg}_FOOT"])
      robot_spec.add_foot_spheres(bodies[f"{leg}_FOOT"], leg, [center], radius)
  else:
    robot_spec.strip_geometry(spec)
    _add_primitive_colliders(spec, with_meshes, by_name)
  robot_spec.add_pd_actuators(spec, LIMITS, lambda j: GAINS, lambda j: j)
  robot_spec.finish(spec, opts, DEFAULT_POSE)
  return spec


@functools.lru_cache(maxsize=4)
def build_model(opts: SimOptions = SimOptions()) -> mujoco.MjModel:
  return build_spec(opts).compile()


@functools.lru_cache(maxsize=1)
def build_visuals() -> mujoco.MjModel:
  """Solo-12 with its URDF's visual meshes, bodies as in build_model: what the viewer draws."""
  visuals = mujoco.MjSpec.from_string(robot_spec.urdf_with_free_base(urdf_path(), BASE, MESH_PREFIX, keep_visual=True))
  visuals.compiler.fusestatic = False
  return visuals.compile()


SOLO12 = RobotDescription(
  name="solo12",
  options=SimOptions,
  build_model=build_model,
  build_spec=build_spec,
  joint_limits=lambda: dict(LIMITS),
  build_visuals=build_visuals,
  base_body=BASE,
  policy_joints=JOINTS,
  feet=FEET,
  gait_phase_offsets=(0.0, 0.5, 0.5, 0.0),  # a trot: FL with HR, FR with HL, half a stride apart
  default_pose=tuple(DEFAULT_POSE.items()),
  actuator_groups=tuple((j, tuple(f"{leg}_{j}" for leg in LEGS)) for j in ("HAA", "HFE", "KFE")),
  mirror_name=mirror_name,
)
"""Solo-12 for the tasks: all 12 joints are the policy's."""
