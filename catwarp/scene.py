"""What the viewer draws, apart from any simulator: the bodies' shapes in their own frames and the
static geometry, as plain numpy arrays that a recording stores and a replay reads back.

A body has up to two layers: `visual`, the robot package's meshes (example-robot-data ships them
for the G1 and Solo-12), and `collision`, the model's primitive colliders (capsules, spheres,
boxes). A body with no visual mesh (the box, the pillars) shows its colliders in both layers. Each
shape is one triangle mesh in its body's frame, so that one pose per body and world, MuJoCo's
xpos (N, nbody, 3) and xquat (N, nbody, 4, w x y z), places every shape: the viewer moves all
worlds of a shape with one batched update.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import trimesh

LAYERS = ("visual", "collision")


@dataclasses.dataclass(frozen=True)
class Shape:
  """One mesh of body `body` (its id in the simulated model) in the body's frame."""

  body: int
  layer: str
  """'visual' or 'collision'."""
  vertices: np.ndarray
  """(V, 3) float32, m, body frame."""
  faces: np.ndarray
  """(F, 3) uint32."""
  color: tuple[int, int, int]


@dataclasses.dataclass(frozen=True)
class SceneGeometry:
  """Every shape of a model: per body (posed every frame) and static (the world body's: terrain
  tiles and borders, drawn once). `body_names` (nbody,) names the simulated model's bodies."""

  body_names: tuple[str, ...]
  shapes: tuple[Shape, ...]
  statics: tuple[Shape, ...]
  """World-body shapes (body 0), their vertices already in the world frame."""

  def to_arrays(self, prefix: str = "scene.") -> dict[str, np.ndarray]:
    """Flat numpy arrays (an npz's contents) from which from_arrays rebuilds this."""
    out = {f"{prefix}body_names": np.array(self.body_names)}
    for kind, shapes in (("shape", self.shapes), ("static", self.statics)):
      out[f"{prefix}{kind}_meta"] = np.array(
        [[s.body, LAYERS.index(s.layer), *s.color] for s in shapes], np.int64
      ).reshape(-1, 5)
      for i, s in enumerate(shapes):
        out[f"{prefix}{kind}{i}_v"] = s.vertices
        out[f"{prefix}{kind}{i}_f"] = s.faces
    return out

  @classmethod
  def from_arrays(cls, arrays, prefix: str = "scene.") -> SceneGeometry:
    def read(kind):
      meta = np.asarray(arrays[f"{prefix}{kind}_meta"]).reshape(-1, 5)
      return tuple(
        Shape(
          int(m[0]),
          LAYERS[int(m[1])],
          np.asarray(arrays[f"{prefix}{kind}{i}_v"], np.float32),
          np.asarray(arrays[f"{prefix}{kind}{i}_f"], np.uint32),
          (int(m[2]), int(m[3]), int(m[4])),
        )  # fmt: skip
        for i, m in enumerate(meta)
      )

    names = tuple(str(n) for n in np.asarray(arrays[f"{prefix}body_names"]))
    return cls(names, read("shape"), read("static"))


def geom_mesh(mjm: mujoco.MjModel, g: int) -> trimesh.Trimesh | None:
  """Mesh of geom g in its own frame (capsules along z, as MuJoCo), or None for planes and others."""
  kind, size = mjm.geom_type[g], mjm.geom_size[g]
  if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
    mesh = trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=[10, 10])
    mesh.apply_translation(-mesh.bounds.mean(0))  # centre it whatever trimesh's convention
    return mesh
  if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
    return trimesh.creation.icosphere(subdivisions=2, radius=size[0])
  if kind == mujoco.mjtGeom.mjGEOM_BOX:
    return trimesh.creation.box(extents=2 * size)
  if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
    return trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=16)
  if kind == mujoco.mjtGeom.mjGEOM_MESH:
    k = mjm.geom_dataid[g]
    v0, nv = mjm.mesh_vertadr[k], mjm.mesh_vertnum[k]
    f0, nf = mjm.mesh_faceadr[k], mjm.mesh_facenum[k]
    return trimesh.Trimesh(mjm.mesh_vert[v0 : v0 + nv], mjm.mesh_face[f0 : f0 + nf], process=False)
  if kind == mujoco.mjtGeom.mjGEOM_HFIELD:
    return hfield_mesh(mjm, g)
  return None


def hfield_mesh(mjm: mujoco.MjModel, g: int, stride: int = 2) -> trimesh.Trimesh:
  """The surface of heightfield geom g in its own frame, every `stride`-th vertex of its grid (row r
  along y, column c along x, z = value x size[2], as MuJoCo reads it); two triangles per cell."""
  h = int(mjm.geom_dataid[g])
  nr, nc = int(mjm.hfield_nrow[h]), int(mjm.hfield_ncol[h])
  sx, sy, sz, _ = mjm.hfield_size[h]
  adr = int(mjm.hfield_adr[h])
  z = mjm.hfield_data[adr : adr + nr * nc].reshape(nr, nc)
  rows, cols = np.arange(0, nr, stride), np.arange(0, nc, stride)
  if rows[-1] != nr - 1:
    rows = np.append(rows, nr - 1)
  if cols[-1] != nc - 1:
    cols = np.append(cols, nc - 1)
  y, x = np.meshgrid(-sy + 2 * sy * rows / (nr - 1), -sx + 2 * sx * cols / (nc - 1), indexing="ij")
  verts = np.stack([x.ravel(), y.ravel(), (z[np.ix_(rows, cols)] * sz).ravel()], 1)
  m, n = len(rows), len(cols)
  i = (np.arange(m - 1)[:, None] * n + np.arange(n - 1)[None, :]).ravel()
  faces = np.concatenate([np.stack([i, i + 1, i + n + 1], 1), np.stack([i, i + n + 1, i + n], 1)])
  return trimesh.Trimesh(vertices=verts, faces=faces, process=False)


def quat_to_mat(q: np.ndarray) -> np.ndarray:
  """(..., 4) unit quaternions (w, x, y, z) -> (..., 3, 3) rotation matrices."""
  w, x, y, z = np.moveaxis(np.asarray(q, np.float64), -1, 0)
  return np.stack(
    [
      np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
      np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
      np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ],
    -2,
  )


def _placed(mesh: trimesh.Trimesh, pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
  """The mesh's vertices moved by the geom's pose (pos, quat w x y z) in its body."""
  return np.asarray(mesh.vertices) @ quat_to_mat(quat).T + pos


def _color(rgba: np.ndarray) -> tuple[int, int, int]:
  return tuple(int(round(255 * float(c))) for c in rgba[:3])  # type: ignore[return-value]


def _merge(parts: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
  verts, faces, n = [], [], 0
  for v, f in parts:
    verts.append(v)
    faces.append(np.asarray(f, np.int64) + n)
    n += len(v)
  return np.concatenate(verts).astype(np.float32), np.concatenate(faces).astype(np.uint32)


def simplify(vertices: np.ndarray, faces: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
  """Vertex clustering: the vertices in each cube of side `cell` (m) merged into their mean, the
  triangles that collapse dropped, repeats kept once (a G1 link's scanned mesh is far finer than
  a browser needs: 5 mm keeps its shape with a quarter of the triangles)."""
  cluster = np.unique(np.floor(vertices / cell).astype(np.int64), axis=0, return_inverse=True)[1].ravel()
  n = int(cluster.max()) + 1
  sums = np.zeros((n, 3))
  np.add.at(sums, cluster, vertices)
  merged = sums / np.bincount(cluster, minlength=n)[:, None]
  f = cluster[np.asarray(faces, np.int64)]
  f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
  first = np.sort(np.unique(np.sort(f, 1), axis=0, return_index=True)[1])
  return merged.astype(np.float32), f[first].astype(np.uint32)


def _is_visual(mjm: mujoco.MjModel, g: int) -> bool:
  """A geom that takes part in no contact (a URDF `<visual>` element, as MuJoCo parses it)."""
  return mjm.geom_contype[g] == 0 and mjm.geom_conaffinity[g] == 0


MESH_CELL = 0.005
"""The visual meshes' clustering cell (m): see simplify."""


def scene_geometry(
  mjm: mujoco.MjModel, visuals: mujoco.MjModel | None = None, cell: float = MESH_CELL
) -> SceneGeometry:
  """The shapes of simulated model `mjm`: its colliders per body (the `collision` layer), the
  visual meshes of `visuals` (a model of the same robot compiled with its visual meshes, bodies
  matched by name) per body (the `visual` layer, simplified to `cell`; 0 keeps every triangle), and
  its world body's geoms (planes left out: the viewer draws the ground). Shapes of one body and
  colour are merged into one mesh."""
  names = tuple(mjm.body(b).name for b in range(mjm.nbody))
  groups: dict[tuple[int, str, tuple[int, int, int]], list] = {}
  statics: list[Shape] = []
  for g in range(mjm.ngeom):
    mesh = geom_mesh(mjm, g)
    if mesh is None:
      continue
    b, color = int(mjm.geom_bodyid[g]), _color(mjm.geom_rgba[g])
    if b == 0:
      verts, faces = _merge([(_placed(mesh, mjm.geom_pos[g], mjm.geom_quat[g]), mesh.faces)])
      statics.append(Shape(0, "visual", verts, faces, color))
      continue
    groups.setdefault((b, "collision", color), []).append(
      (_placed(mesh, mjm.geom_pos[g], mjm.geom_quat[g]), mesh.faces)
    )
  if visuals is not None:
    by_name = {n: b for b, n in enumerate(names)}
    for g in range(visuals.ngeom):
      name = visuals.body(visuals.geom_bodyid[g]).name
      if not _is_visual(visuals, g) or name not in by_name or visuals.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH:
        continue
      mesh = geom_mesh(visuals, g)
      key = (by_name[name], "visual", _color(visuals.geom_rgba[g]))
      groups.setdefault(key, []).append((_placed(mesh, visuals.geom_pos[g], visuals.geom_quat[g]), mesh.faces))
  with_visual = {b for (b, layer, _) in groups if layer == "visual"}
  shapes = []
  for (b, layer, color), parts in sorted(groups.items()):
    verts, faces = _merge(parts)
    if layer == "visual" and cell > 0:
      verts, faces = simplify(verts, faces, cell)
    shapes.append(Shape(b, layer, verts, faces, color))
    if layer == "collision" and b not in with_visual:  # the box, the pillars: their colliders are their look
      shapes.append(Shape(b, "visual", verts, faces, color))
  return SceneGeometry(names, tuple(shapes), tuple(statics))


def task_geometry(env) -> SceneGeometry:
  """The shapes of `env`'s model, with its robot's visual meshes when the task has a robot
  description (LeggedTask's `description`)."""
  description = getattr(env.task, "description", None)
  return scene_geometry(env.mjm, description.build_visuals() if description is not None else None)


def display_offsets(env, nshow: int, spacing: float = 2.0) -> np.ndarray:
  """(nshow, 3) where the first nshow worlds are drawn relative to where they are simulated: on
  flat ground side by side along y, `spacing` m apart, centred on y = 0 (every world is simulated
  at the origin); on a terrain (catwarp.capabilities.TiledTerrain) where they walk."""
  from catwarp.capabilities import TiledTerrain

  out = np.zeros((nshow, 3), np.float32)
  if not isinstance(env.task, TiledTerrain):
    out[:, 1] = (np.arange(nshow) - (nshow - 1) / 2) * spacing
  return out
