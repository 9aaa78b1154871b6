"""Unitree G1 (29 dof) from example-robot-data, built into a MuJoCo model with MjSpec at run time.

The URDF's meshes are used once, to fit primitive colliders (one capsule per link); the compiled
model has no meshes. Feet collide through four spheres each, at the contact points the URDF names.
Every joint gets a PD position actuator (Eq. 4) with the URDF effort limit as force range.
"""

from __future__ import annotations

import dataclasses
import functools
import pathlib

import mujoco
import numpy as np

from catwarp.robots import urdf as urdf_io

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
# Table I groups: leg / ankle / arm; the G1's waist motors are grouped with the class they match.
ANKLE_KEYWORDS = ("ankle",)
ARM_KEYWORDS = ("shoulder", "elbow", "wrist")

# Standing pose q_0 (rad); joints not listed are 0.
DEFAULT_POSE = {
  "left_hip_pitch_joint": -0.20, "right_hip_pitch_joint": -0.20,
  "left_knee_joint": 0.42, "right_knee_joint": 0.42,
  "left_ankle_pitch_joint": -0.23, "right_ankle_pitch_joint": -0.23,
  "left_shoulder_pitch_joint": 0.20, "right_shoulder_pitch_joint": 0.20,
  "left_shoulder_roll_joint": 0.20, "right_shoulder_roll_joint": -0.20,
  "left_elbow_joint": 0.90, "right_elbow_joint": 0.90,
}  # fmt: skip


@dataclasses.dataclass(frozen=True)
class PDGains:
  kp: float
  kd: float
  armature: float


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
class G1Options:
  """Simulation options of the built model."""

  timestep: float = 0.005
  """Physics step in seconds (200 Hz); the policy runs every `decimation` steps."""
  iterations: int = 5
  """Newton solver iterations per step."""
  ls_iterations: int = 10
  """Line-search iterations per solver iteration."""
  floor: bool = True
  """Add a flat ground plane."""
  imu: bool = True
  """Add the pelvis IMU's sensors (gyro, velocimeter, orientation): for deployment-like observations
  and export; the training observations are read from the state, so they only cost time there."""
  imu_accelerometer: bool = True
  """Add an accelerometer to the pelvis IMU (costs one post-constraint RNE pass per step)."""

  def validate(self) -> None:
    from catwarp.config import require, require_finite

    require_finite(self, "robot")
    require(self.timestep > 0, "robot", "timestep", "must be > 0", self.timestep)
    for name in ("iterations", "ls_iterations"):
      require(getattr(self, name) >= 1, "robot", name, "must be >= 1", getattr(self, name))


def urdf_path() -> pathlib.Path:
  return urdf_io.robot_file(URDF)


def _urdf_text_with_free_base(path: pathlib.Path) -> str:
  text = path.read_text()
  text = text.replace(MESH_PREFIX, str(path.parent.parent / "meshes") + "/")
  # The file keeps its world link and floating joint commented out; MuJoCo reads `floating` as a free joint.
  free = (
    '<link name="world"/><joint name="floating_base_joint" type="floating">'
    '<parent link="world"/><child link="pelvis"/></joint>'
  )
  return text.replace('<link name="pelvis">', free + '<link name="pelvis">', 1)


def _fit_capsule(verts: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
  """Capsule along the principal axis of a point cloud (body frame): end points and radius."""
  center = verts.mean(0)
  x = verts - center
  _, _, vt = np.linalg.svd(x, full_matrices=False)
  axis = vt[0]
  t = x @ axis
  radial = np.linalg.norm(x - np.outer(t, axis), axis=1)
  radius = float(np.percentile(radial, 70))
  lo, hi = np.percentile(t, 2), np.percentile(t, 98)
  half = max(0.0, (hi - lo) / 2 - radius)
  mid = center + axis * (lo + hi) / 2
  return mid - axis * half, mid + axis * half, radius


def _mesh_points_by_body(mjm: mujoco.MjModel) -> dict[int, np.ndarray]:
  """Vertices of every mesh geom, expressed in its body's frame, grouped by body id."""
  out: dict[int, list[np.ndarray]] = {}
  for g in range(mjm.ngeom):
    if mjm.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH:
      continue
    k = mjm.geom_dataid[g]
    v = mjm.mesh_vert[mjm.mesh_vertadr[k] : mjm.mesh_vertadr[k] + mjm.mesh_vertnum[k]]
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, mjm.geom_quat[g])
    out.setdefault(int(mjm.geom_bodyid[g]), []).append(v @ rot.reshape(3, 3).T + mjm.geom_pos[g])
  return {b: np.concatenate(p) for b, p in out.items()}


def build_spec(opts: G1Options = G1Options()) -> mujoco.MjSpec:
  """G1 as an MjSpec: free base, primitive colliders, PD actuators, IMU, `stand` keyframe."""
  path = urdf_path()
  spec = mujoco.MjSpec.from_string(_urdf_text_with_free_base(path))
  spec.compiler.discardvisual = False  # visual meshes carry the shape we fit capsules to
  spec.compiler.fusestatic = True
  with_meshes = spec.compile()
  points = _mesh_points_by_body(with_meshes)
  foot_points = {
    with_meshes.geom_bodyid[g]: [] for g in range(with_meshes.ngeom) if with_meshes.geom_type[g] == 2
  }
  for g in range(with_meshes.ngeom):
    if with_meshes.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
      foot_points[with_meshes.geom_bodyid[g]].append(with_meshes.geom_pos[g].copy())

  for geom in list(spec.geoms):
    spec.delete(geom)
  for mesh in list(spec.meshes):
    spec.delete(mesh)

  limits = urdf_io.read_joint_limits(path)
  bodies = {b.name: b for b in spec.bodies}
  for bid, verts in points.items():
    name = with_meshes.body(bid).name
    body = spec.worldbody if bid == 0 else bodies[name]
    if name in FEET:
      continue
    a, b, r = _fit_capsule(verts)
    body.add_geom(
      name=f"{name}_collider", type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=np.concatenate([a, b]), size=[r, 0, 0],
      contype=0, conaffinity=1, group=1, rgba=[0.7, 0.7, 0.75, 1], mass=0, density=0,
    )  # fmt: skip
  for bid, pts in foot_points.items():
    name = with_meshes.body(bid).name
    side = "left" if name.startswith("left") else "right"
    for i, p in enumerate(pts):
      # URDF spheres have radius 0.005: lift the larger sphere so the sole stays where the URDF puts it.
      pos = np.array(p) + [0, 0, FOOT_SPHERE_RADIUS - 0.005]
      bodies[name].add_geom(
        name=f"{side}_foot_{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=pos, size=[FOOT_SPHERE_RADIUS, 0, 0],
        contype=2, conaffinity=3, friction=[1.0, 0.005, 0.0001], group=1, rgba=[0.2, 0.6, 0.9, 1], density=0,
      )  # fmt: skip

  # Free joint and PD actuators on every hinge.
  for j in spec.joints:
    if j.type == mujoco.mjtJoint.mjJNT_FREE:
      continue
    lim = limits[j.name]
    gains = pd_gains(j.name)
    j.armature = gains.armature
    act = spec.add_actuator(name=j.name.removesuffix("_joint"), target=j.name)
    act.trntype = mujoco.mjtTrn.mjTRN_JOINT
    act.set_to_position(kp=gains.kp, kv=gains.kd)
    act.forcelimited = True
    act.forcerange = [-lim.effort, lim.effort]
    act.ctrllimited = False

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

  if opts.floor:
    spec.worldbody.add_geom(
      name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], contype=1, conaffinity=0,
      friction=[1.0, 0.005, 0.0001], rgba=[0.35, 0.4, 0.45, 1],
    )  # fmt: skip
    spec.worldbody.add_light(pos=[0, 0, 4], dir=[0, 0, -1])

  spec.option.timestep = opts.timestep
  spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
  spec.option.solver = mujoco.mjtSolver.mjSOL_NEWTON
  spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
  spec.option.iterations = opts.iterations
  spec.option.ls_iterations = opts.ls_iterations
  spec.compiler.discardvisual = True
  _add_stand_keyframe(spec)
  return spec


def _add_stand_keyframe(spec: mujoco.MjSpec) -> None:
  """Keyframe `stand`: DEFAULT_POSE with the base height that puts the lowest sole on z = 0."""
  m = spec.compile()
  d = mujoco.MjData(m)
  qpos = m.qpos0.copy()
  for name, value in DEFAULT_POSE.items():
    qpos[m.jnt_qposadr[m.joint(name).id]] = value
  qpos[2] = 1.0
  d.qpos[:] = qpos
  mujoco.mj_kinematics(m, d)
  feet = [g for g in range(m.ngeom) if "_foot_" in m.geom(g).name]
  lowest = min(d.geom_xpos[g][2] - m.geom_size[g][0] for g in feet)
  qpos[2] = 1.0 - lowest + 0.002
  ctrl = np.array([qpos[m.jnt_qposadr[m.actuator_trnid[a, 0]]] for a in range(m.nu)])
  spec.add_key(name="stand", qpos=qpos, ctrl=ctrl)


@functools.lru_cache(maxsize=4)
def build_model(opts: G1Options = G1Options()) -> mujoco.MjModel:
  return build_spec(opts).compile()


def joint_class(joint: str) -> str:
  """Table I limit class of a joint: 'leg', 'ankle' or 'arm'."""
  if any(k in joint for k in ANKLE_KEYWORDS):
    return "ankle"
  if any(k in joint for k in ARM_KEYWORDS):
    return "arm"
  return "leg"
