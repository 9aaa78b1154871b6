"""MjSpec helpers every robot builder uses: a URDF with a free base, primitive colliders fitted to
its meshes, foot spheres, PD position actuators (Eq. 4), a floor, solver options and a standing
keyframe. A robot module (g1.py, solo12.py) says which links, joints and gains; these say how."""

from __future__ import annotations

import dataclasses
import pathlib
import re
from collections.abc import Callable, Iterable, Mapping

import mujoco
import numpy as np

from catwarp.robots.urdf import JointLimits

COLLISIONS = ("primitives", "meshes")
"""The collider sets a robot can be built with (SimOptions.collision)."""
ROBOT_GROUP = 1
"""The geom group of every robot collider (the viewer's `Show collision` draws this group)."""
COLLIDER = dict(contype=0, conaffinity=1, group=ROBOT_GROUP, rgba=[0.7, 0.7, 0.75, 1], mass=0, density=0)
"""What every collider of a robot's body but its feet is: it touches the ground (contype 1) and
props, never the robot itself, and adds no mass (the URDF's inertials hold it)."""


@dataclasses.dataclass(frozen=True)
class SimOptions:
  """Simulation options of a built robot model (the task's `--robot.*` options)."""

  timestep: float = 0.005
  """Physics step in seconds (200 Hz); the policy runs every `decimation` steps."""
  iterations: int = 5
  """Newton solver iterations per step."""
  ls_iterations: int = 10
  """Line-search iterations per solver iteration."""
  floor: bool = True
  """Add a flat ground plane."""
  collision: str = "primitives"
  """The robot's colliders: `primitives` (capsules and boxes fitted to its meshes: what the tasks
  train with) or `meshes` (the robot package's own collision geometry, meshes colliding as their
  convex hulls; the feet keep their spheres): a sim-to-sim variant."""

  def validate(self) -> None:
    from catwarp.config import require, require_finite

    require_finite(self, "robot")
    require(
      self.collision in COLLISIONS, "robot", "collision", f"must be one of {', '.join(COLLISIONS)}", self.collision
    )
    require(self.timestep > 0, "robot", "timestep", "must be > 0", self.timestep)
    for name in ("iterations", "ls_iterations"):
      require(getattr(self, name) >= 1, "robot", name, "must be >= 1", getattr(self, name))


@dataclasses.dataclass(frozen=True)
class PDGains:
  kp: float
  """N m/rad."""
  kd: float
  """N m s/rad."""
  armature: float
  """Reflected rotor inertia, kg m^2."""


def urdf_with_free_base(path: pathlib.Path, base_link: str, mesh_prefix: str, keep_visual: bool = False) -> str:
  """The URDF's text with `package://` mesh paths made absolute and a floating joint (MuJoCo's free
  joint) from a world link to `base_link`. With `keep_visual` MuJoCo's parser keeps the `<visual>`
  meshes too (it drops them while parsing otherwise: links with no `<collision>` would have none)."""
  text = path.read_text().replace(mesh_prefix, str(path.parent.parent / "meshes") + "/")
  if keep_visual:
    text = re.sub(r"(<robot[^>]*>)", r'\1<mujoco><compiler discardvisual="false"/></mujoco>', text, count=1)
  free = (
    '<link name="world"/><joint name="floating_base_joint" type="floating">'
    f'<parent link="world"/><child link="{base_link}"/></joint>'
  )
  anchor = f'<link name="{base_link}">'
  if anchor not in text:
    raise ValueError(f"{path.name} has no link {base_link!r}")
  return text.replace(anchor, free + anchor, 1)


def mesh_points_by_body(mjm: mujoco.MjModel) -> dict[int, np.ndarray]:
  """Vertices (k, 3) of every mesh geom, in its body's frame, grouped by body id."""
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


def fit_capsule(verts: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
  """Capsule along the principal axis of a point cloud (k, 3): end points (3,), (3,) and radius."""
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


def strip_geometry(spec: mujoco.MjSpec) -> None:
  """Delete every geom and mesh (after their points were read from a compiled copy of the spec):
  colliders are added back as primitives. On a spec that was never compiled this takes ~6 ms for
  the G1; on a compiled one, 0.4 s."""
  for geom in list(spec.geoms):
    spec.delete(geom)
  for mesh in list(spec.meshes):
    spec.delete(mesh)


def add_capsule_colliders(spec: mujoco.MjSpec, with_meshes: mujoco.MjModel, skip: Iterable[str] = ()) -> None:
  """One capsule per body with meshes, fitted to them; bodies in `skip` (the feet) get none. The
  capsules collide with the ground only (contype 0, conaffinity 1)."""
  skip = set(skip)
  bodies = {b.name: b for b in spec.bodies}
  for bid, verts in mesh_points_by_body(with_meshes).items():
    name = with_meshes.body(bid).name
    if name in skip:
      continue
    a, b, r = fit_capsule(verts)
    body = spec.worldbody if bid == 0 else bodies[name]
    body.add_geom(
      name=f"{name}_collider", type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=np.concatenate([a, b]), size=[r, 0, 0],
      **COLLIDER,
    )  # fmt: skip


def mesh_points_by_mesh(mjm: mujoco.MjModel, body: int) -> dict[str, np.ndarray]:
  """Vertices (k, 3) of each distinct mesh on `body`, in the body's frame, by mesh name (a URDF's
  visual and collision copies of one mesh count once)."""
  out: dict[str, np.ndarray] = {}
  for g in range(mjm.ngeom):
    if mjm.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH or mjm.geom_bodyid[g] != body:
      continue
    k = mjm.geom_dataid[g]
    v = mjm.mesh_vert[mjm.mesh_vertadr[k] : mjm.mesh_vertadr[k] + mjm.mesh_vertnum[k]]
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, mjm.geom_quat[g])
    out.setdefault(mjm.mesh(k).name, v @ rot.reshape(3, 3).T + mjm.geom_pos[g])
  return out


@dataclasses.dataclass(frozen=True)
class Primitive:
  """A collider in its body's frame: a capsule (fromto (6,), radius) or a box (pos, rotation (3, 3)
  whose columns are its axes, half sizes (3,))."""

  kind: str  # "capsule" or "box"
  fromto: np.ndarray | None = None
  radius: float = 0.0
  pos: np.ndarray | None = None
  rot: np.ndarray | None = None
  half: np.ndarray | None = None

  @property
  def volume(self) -> float:
    if self.kind == "capsule":
      length = float(np.linalg.norm(self.fromto[3:] - self.fromto[:3]))
      return np.pi * self.radius**2 * length + 4 / 3 * np.pi * self.radius**3
    return float(8 * np.prod(self.half))

  def distance(self, points: np.ndarray) -> np.ndarray:
    """(k,) distance of each point (k, 3) outside the primitive, 0 inside."""
    if self.kind == "capsule":
      a, b = self.fromto[:3], self.fromto[3:]
      ab = b - a
      t = np.clip((points - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0)
      return np.maximum(np.linalg.norm(points - (a + np.outer(t, ab)), axis=1) - self.radius, 0.0)
    q = np.abs((points - self.pos) @ self.rot) - self.half
    return np.linalg.norm(np.maximum(q, 0.0), axis=1)


def _covering_capsule(verts: np.ndarray, tol: float) -> Primitive:
  """The capsule along the points' principal axis that leaves none more than tol outside it."""
  center = verts.mean(0)
  x = verts - center
  axis = np.linalg.svd(x, full_matrices=False)[2][0]
  t = x @ axis
  rho = np.linalg.norm(x - np.outer(t, axis), axis=1)
  r = max(float(rho.max()) - tol, 0.005)
  reach = np.sqrt(np.maximum((r + tol) ** 2 - rho**2, 0.0))  # how far along the axis each point is covered
  lo, hi = float(np.min(t + reach)), float(np.max(t - reach))
  if lo > hi:  # a sphere is enough: centre it between the two bounds
    lo = hi = 0.5 * (lo + hi)
  return Primitive("capsule", fromto=np.concatenate([center + lo * axis, center + hi * axis]), radius=r)


def _covering_box(verts: np.ndarray, rot: np.ndarray) -> Primitive:
  """The box with axes `rot` (columns) that holds every point."""
  local = verts @ rot
  lo, hi = local.min(0), local.max(0)
  return Primitive("box", pos=rot @ ((lo + hi) / 2), rot=rot, half=np.maximum((hi - lo) / 2, 0.002))


def covering_primitive(verts: np.ndarray, tol: float) -> Primitive:
  """The smallest of a capsule and two boxes (on the points' principal axes, on the body's axes)
  that leave no point (k, 3) more than tol outside."""
  axes = np.linalg.svd(verts - verts.mean(0), full_matrices=False)[2].T
  if np.linalg.det(axes) < 0:
    axes[:, 2] = -axes[:, 2]
  options = [_covering_capsule(verts, tol), _covering_box(verts, axes), _covering_box(verts, np.eye(3))]
  return min(options, key=lambda p: p.volume)


def add_covering_colliders(spec: mujoco.MjSpec, with_visuals: mujoco.MjModel, links: Iterable[str], tol: float) -> None:
  """Colliders on each of `links` that cover its meshes (visual ones included): one primitive per
  mesh, largest first, a mesh already within tol of the link's earlier primitives adding none. They
  collide with the ground and with objects (contype 0, conaffinity 1), as add_capsule_colliders'."""
  bodies = {b.name: b for b in spec.bodies}
  for link in links:
    meshes = mesh_points_by_mesh(with_visuals, with_visuals.body(link).id)
    made: list[Primitive] = []
    for verts in sorted(meshes.values(), key=lambda v: -float(np.prod(np.ptp(v, axis=0)))):
      if made and np.min([p.distance(verts) for p in made], axis=0).max() <= tol:
        continue
      made.append(covering_primitive(verts, tol))
    for i, prim in enumerate(made):
      common = dict(name=f"{link}_collider_{i}", **COLLIDER)
      if prim.kind == "capsule":
        bodies[link].add_geom(
          type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=prim.fromto, size=[prim.radius, 0, 0], **common
        )
      else:
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, prim.rot.flatten())
        bodies[link].add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=prim.pos, quat=quat, size=prim.half, **common)


def keep_package_colliders(spec: mujoco.MjSpec, skip: Iterable[str] = ()) -> None:
  """The `meshes` collider set: the geoms the URDF's `<collision>` elements gave (meshes, which
  MuJoCo collides as their convex hulls, and its primitives), each made a COLLIDER named
  `{link}_collider_{i}` after the URDF link that holds it (the spec is not compiled yet: a link that
  fusestatic merges into its parent keeps its name here); those of the bodies in `skip` (the feet:
  the builder adds their spheres) are deleted. Call it where the primitive set strips the geometry
  (strip_geometry), on a spec that has not been compiled: deleting from a compiled one is ~50x slower."""
  skip, count = set(skip), {}
  for geom in list(spec.geoms):
    body = geom.parent.name
    if body in skip:
      spec.delete(geom)
      continue
    i = count[body] = count.get(body, -1) + 1
    geom.name = f"{body}_collider_{i}"
    for key, value in COLLIDER.items():
      setattr(geom, key, value)


FOOT_FRICTION = (1.0, 0.005, 0.0001)


def add_foot_spheres(body: mujoco.MjsBody, name: str, centers: Iterable[np.ndarray], radius: float) -> None:
  """Massless contact spheres `{name}_foot_{i}` on a foot body, at `centers` (body frame). They collide
  with the ground and with each other's feet (contype 2, conaffinity 3)."""
  for i, p in enumerate(centers):
    body.add_geom(
      name=f"{name}_foot_{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=np.asarray(p), size=[radius, 0, 0],
      contype=2, conaffinity=3, friction=list(FOOT_FRICTION), group=ROBOT_GROUP, rgba=[0.2, 0.6, 0.9, 1], density=0,
    )  # fmt: skip


def add_pd_actuators(
  spec: mujoco.MjSpec, limits: Mapping[str, JointLimits], gains: Callable[[str], PDGains], name: Callable[[str], str]
) -> None:
  """A PD position actuator (Eq. 4) on every hinge: gains(joint), force range +-limits[joint].effort,
  named name(joint)."""
  for j in spec.joints:
    if j.type == mujoco.mjtJoint.mjJNT_FREE:
      continue
    g = gains(j.name)
    j.armature = g.armature
    act = spec.add_actuator(name=name(j.name), target=j.name)
    act.trntype = mujoco.mjtTrn.mjTRN_JOINT
    act.set_to_position(kp=g.kp, kv=g.kd)
    act.forcelimited = True
    act.forcerange = [-limits[j.name].effort, limits[j.name].effort]
    act.ctrllimited = False


def add_floor(spec: mujoco.MjSpec) -> None:
  """A ground plane on the world body (contype 1: the feet's and the colliders' ground) and a light."""
  spec.worldbody.add_geom(
    name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], contype=1, conaffinity=0,
    friction=list(FOOT_FRICTION), rgba=[0.35, 0.4, 0.45, 1],
  )  # fmt: skip
  spec.worldbody.add_light(pos=[0, 0, 4], dir=[0, 0, -1])


def set_solver(spec: mujoco.MjSpec, opts: SimOptions) -> None:
  """Implicit-fast integration, Newton solver with pyramidal cones, the options' step and iterations."""
  spec.option.timestep = opts.timestep
  spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
  spec.option.solver = mujoco.mjtSolver.mjSOL_NEWTON
  spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
  spec.option.iterations = opts.iterations
  spec.option.ls_iterations = opts.ls_iterations


def add_stand_keyframe(spec: mujoco.MjSpec, pose: Mapping[str, float], lift: float = 0.002) -> None:
  """Keyframe `stand`: the joints at `pose` (others at 0, rad), the base at the height that puts the
  lowest foot sphere `lift` m above z = 0, and every actuator's target at its joint's pose."""
  m = spec.compile()
  d = mujoco.MjData(m)
  qpos = m.qpos0.copy()
  for name, value in pose.items():
    qpos[m.jnt_qposadr[m.joint(name).id]] = value
  qpos[2] = 1.0
  d.qpos[:] = qpos
  mujoco.mj_kinematics(m, d)
  feet = [g for g in range(m.ngeom) if "_foot_" in m.geom(g).name]
  lowest = min(d.geom_xpos[g][2] - m.geom_size[g][0] for g in feet)
  qpos[2] = 1.0 - lowest + lift
  ctrl = np.array([qpos[m.jnt_qposadr[m.actuator_trnid[a, 0]]] for a in range(m.nu)])
  spec.add_key(name="stand", qpos=qpos, ctrl=ctrl)


def finish(spec: mujoco.MjSpec, opts: SimOptions, pose: Mapping[str, float]) -> None:
  """The last steps of every builder: the floor (when opts.floor), the solver options, no visual
  geoms, and the `stand` keyframe at `pose`."""
  if opts.floor:
    add_floor(spec)
  set_solver(spec, opts)
  spec.compiler.discardvisual = True
  add_stand_keyframe(spec, pose)
