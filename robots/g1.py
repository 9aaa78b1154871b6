"""Unitree G1 (29 dof) from example-robot-data, built into a MuJoCo model with MjSpec at run time.

The URDF's meshes are used once, to fit primitive colliders; the compiled model has no meshes. The
pelvis and legs get one capsule per link fitted to their collision meshes, the feet four spheres
each at the contact points the URDF names, and the upper body (waist, torso with head, arms, rubber
hands) primitives that cover its visual meshes to within UPPER_BODY_TOL, so that a held box touches
the robot where the real one has material.
Every joint gets a PD position actuator (Eq. 4) with the URDF effort limit as force range. `G1` is
the description the tasks read.
"""

from __future__ import annotations

import dataclasses
import functools
import pathlib

import mujoco
import numpy as np

from catwarp.robots import spec as robot_spec
from catwarp.robots import urdf as urdf_io
from catwarp.robots.description import RobotDescription
from catwarp.robots.spec import PDGains, SimOptions

URDF = "g1_description/urdf/g1_29dof_rev_1_0.urdf"
MESH_PREFIX = "package://example-robot-data/robots/g1_description/meshes/"
PELVIS = "pelvis"

LEG_JOINTS = (
  "left_hip_pitch_joint", "left_hip_roll_joint", "left_hip_yaw_joint",
  "left_knee_joint", "left_ankle_pitch_joint", "left_ankle_roll_joint",
  "right_hip_pitch_joint", "right_hip_roll_joint", "right_hip_yaw_joint",
  "right_knee_joint", "right_ankle_pitch_joint", "right_ankle_roll_joint",
)  # fmt: skip
FEET = ("left_ankle_roll_link", "right_ankle_roll_link")
FOOT_SPHERE_RADIUS = 0.015
ARM_LINKS = ("shoulder_pitch_link", "shoulder_roll_link", "shoulder_yaw_link", "elbow_link",
             "wrist_roll_link", "wrist_pitch_link", "wrist_yaw_link")  # fmt: skip
UPPER_BODY = ("waist_yaw_link", "waist_roll_link", "torso_link") + tuple(
  f"{side}_{link}" for side in ("left", "right") for link in ARM_LINKS
)
"""The links whose colliders cover their meshes (add_covering_colliders); the wrist yaw links carry the
rubber hands, the torso its head and logo (fixed links, fused into them)."""
UPPER_BODY_TOL = 0.01
"""No vertex of an upper-body link's meshes lies farther than this (m) outside its colliders."""

# Standing pose q_0 (rad); joints not listed are 0.
DEFAULT_POSE = {
  "left_hip_pitch_joint": -0.20, "right_hip_pitch_joint": -0.20,
  "left_knee_joint": 0.42, "right_knee_joint": 0.42,
  "left_ankle_pitch_joint": -0.23, "right_ankle_pitch_joint": -0.23,
  "left_shoulder_pitch_joint": 0.20, "right_shoulder_pitch_joint": 0.20,
  "left_shoulder_roll_joint": 0.20, "right_shoulder_roll_joint": -0.20,
  "left_elbow_joint": 0.90, "right_elbow_joint": 0.90,
}  # fmt: skip


def pd_gains(joint: str) -> PDGains:
  """Per-joint PD gains (N m/rad, N m s/rad) and reflected rotor inertia (kg m^2)."""
  if "ankle" in joint:
    return PDGains(40.0, 2.0, 0.01)
  if "knee" in joint or "hip_roll" in joint:
    return PDGains(150.0, 4.0, 0.025)
  if "hip" in joint or "waist_yaw" in joint:
    return PDGains(100.0, 3.0, 0.02)
  if "waist" in joint:
    return PDGains(100.0, 3.0, 0.01)
  if "wrist_pitch" in joint or "wrist_yaw" in joint:
    return PDGains(10.0, 0.5, 0.005)
  return PDGains(40.0, 1.5, 0.01)  # shoulders, elbows, wrist roll


@dataclasses.dataclass(frozen=True)
class G1Options(SimOptions):
  """Simulation options of the built model."""

  imu: bool = True
  """Add the pelvis IMU's sensors (gyro, velocimeter, orientation): for deployment-like observations
  and export; the training observations are read from the state, so they only cost time there."""
  imu_accelerometer: bool = True
  """Add an accelerometer to the pelvis IMU (costs one post-constraint RNE pass per step)."""
  arm_contacts: bool = True
  """The arms' colliders (shoulders to hands, 16 of the 40) touch the ground and objects. Off, they
  collide with nothing, so the compiler drops them (massless, they change no inertia): a walking G1
  touches the ground with its arms only in a fall, which ends the episode anyway, and on a
  heightfield terrain the broadphase then pairs 24 colliders with each tile rather than 40
  (g1-rough's default; g1-box needs them for the box)."""
  sole_spheres: int = 2
  """Contact spheres along each side of a sole, heel to toe. 2: the URDF's four contact points
  (heel and toe of each side), which leave the middle 14 cm of the sole without a collider, so that
  a stair's edge under the mid-foot passes between them and the foot pivots on one end. More:
  that many evenly spaced along each side (the URDF's four first, the others after them); a terrain
  task sizes its constraint rows from them (tasks/rough.py, rows_for: 192 a world for 5)."""

  def validate(self) -> None:
    from catwarp.config import require

    super().validate()
    require(2 <= self.sole_spheres <= 10, "robot", "sole_spheres", "must lie in [2, 10]", self.sole_spheres)


def sole_points(points: list[np.ndarray], per_side: int) -> list[np.ndarray]:
  """A foot's contact points, (3,) each in its body frame: `points` (the URDF's heel and toe point of
  each side, 4) first, then per_side - 2 more on each side, evenly spaced between its heel and toe
  point (the side's rearmost and foremost along x)."""
  if per_side < 2:
    raise ValueError(f"sole_spheres must be >= 2, got {per_side}")
  out = [np.asarray(p, np.float64) for p in points]
  for side in (1.0, -1.0):  # y > 0, then y < 0
    mine = sorted((p for p in out[: len(points)] if np.sign(p[1]) == side), key=lambda p: p[0])
    if len(mine) < 2:
      raise ValueError(f"a foot side needs a heel and a toe point, found {len(mine)} at y sign {side:+.0f}")
    heel, toe = mine[0], mine[-1]
    out += [heel + (toe - heel) * (k / (per_side - 1)) for k in range(1, per_side - 1)]
  return out


def mirror_name(name: str) -> str:
  """The G1's left and right links and joints swapped (the waist's map to themselves)."""
  return name.replace("left_", "\0").replace("right_", "left_").replace("\0", "right_")


def urdf_path() -> pathlib.Path:
  return urdf_io.robot_file(URDF)


@functools.lru_cache(maxsize=1)
def build_visuals() -> mujoco.MjModel:
  """The G1 with its URDF's visual meshes (geoms that take part in no contact), its fixed links
  (hands, head) fused as in build_model: the colliders are fitted to it and the viewer draws it."""
  visuals = mujoco.MjSpec.from_string(
    robot_spec.urdf_with_free_base(urdf_path(), PELVIS, MESH_PREFIX, keep_visual=True)
  )
  visuals.compiler.fusestatic = True
  return visuals.compile()


def build_spec(opts: G1Options = G1Options()) -> mujoco.MjSpec:
  """G1 as an MjSpec: free base, colliders (fitted primitives, or with `opts.collision` "meshes"
  the URDF's collision geometry), foot spheres, PD actuators, IMU, `stand` keyframe."""
  path = urdf_path()
  spec = mujoco.MjSpec.from_string(robot_spec.urdf_with_free_base(path, PELVIS, MESH_PREFIX))
  spec.compiler.discardvisual = False  # visual meshes carry the shape we fit capsules to
  spec.compiler.fusestatic = True
  with_meshes = spec.copy().compile()  # a compiled spec deletes geoms 50x slower: strip this one uncompiled
  # the URDF's contact points of each foot: its collision spheres (radius 0.005)
  foot_points: dict[str, list[np.ndarray]] = {}
  for g in range(with_meshes.ngeom):
    if with_meshes.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
      foot_points.setdefault(with_meshes.body(with_meshes.geom_bodyid[g]).name, []).append(
        with_meshes.geom_pos[g].copy()
      )
  if opts.collision == "meshes":  # the URDF's collision meshes, and its shoulder cylinders
    robot_spec.keep_package_colliders(spec, skip=FEET)
  else:
    robot_spec.strip_geometry(spec)
    robot_spec.add_capsule_colliders(spec, with_meshes, skip=FEET + UPPER_BODY)
    robot_spec.add_covering_colliders(spec, build_visuals(), UPPER_BODY, UPPER_BODY_TOL)
  if not opts.arm_contacts:
    for geom in spec.geoms:
      if geom.parent.name.endswith(ARM_LINKS):
        geom.contype, geom.conaffinity = 0, 0
  bodies = {b.name: b for b in spec.bodies}
  for name, pts in foot_points.items():
    # lift the larger sphere so that the sole stays where the URDF puts it
    centers = [np.array(p) + [0, 0, FOOT_SPHERE_RADIUS - 0.005] for p in sole_points(pts, opts.sole_spheres)]
    robot_spec.add_foot_spheres(
      bodies[name], "left" if name.startswith("left") else "right", centers, FOOT_SPHERE_RADIUS
    )
  robot_spec.add_pd_actuators(spec, urdf_io.read_joint_limits(path), pd_gains, lambda j: j.removesuffix("_joint"))

  pelvis = bodies[PELVIS]
  imu = urdf_io.read_fixed_joint_origin(path, "imu_in_pelvis_joint")
  pelvis.add_site(name="imu", pos=imu, size=[0.01, 0, 0])
  sensors = [
    (mujoco.mjtSensor.mjSENS_GYRO, "imu_gyro"),
    (mujoco.mjtSensor.mjSENS_VELOCIMETER, "imu_linvel"),
    (mujoco.mjtSensor.mjSENS_FRAMEQUAT, "imu_quat"),
  ] + ([(mujoco.mjtSensor.mjSENS_ACCELEROMETER, "imu_acc")] if opts.imu_accelerometer else [])
  for kind, sname in sensors if opts.imu else []:
    s = spec.add_sensor(name=sname, type=kind, objname="imu")
    s.objtype = mujoco.mjtObj.mjOBJ_SITE

  robot_spec.finish(spec, opts, DEFAULT_POSE)
  return spec


@functools.lru_cache(maxsize=4)
def build_model(opts: G1Options = G1Options()) -> mujoco.MjModel:
  return build_spec(opts).compile()


def joint_limits() -> dict[str, urdf_io.JointLimits]:
  return urdf_io.read_joint_limits(urdf_path())


G1 = RobotDescription(
  name="g1",
  options=G1Options,
  build_model=build_model,
  build_spec=build_spec,
  joint_limits=joint_limits,
  build_visuals=build_visuals,
  base_body=PELVIS,
  policy_joints=LEG_JOINTS,
  feet=FEET,
  gait_phase_offsets=(0.0, 0.5),  # left at phi, right half a stride later
  default_pose=tuple(DEFAULT_POSE.items()),
  actuator_groups=(
    ("leg", tuple(j for j in LEG_JOINTS if "ankle" not in j)),
    ("ankle", tuple(j for j in LEG_JOINTS if "ankle" in j)),
  ),
  mirror_name=mirror_name,
)
"""The Unitree G1 (29 dof) for the tasks: its 12 leg joints are the policy's; waist and arms hold the keyframe."""
