"""Browser viewer of policy rollouts with viser: `catwarp view --checkpoint runs/<run>`.

Each shown world's collision geoms (capsules, spheres, boxes) become viser meshes whose poses are
updated from MuJoCo-Warp's geom_xpos / geom_xmat after every policy step. The world body's geoms
(a terrain's heightfield tiles and border boxes) are drawn once; on a terrain every shown world is
drawn where it walks, on flat ground the worlds are set `spacing` apart.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np
import trimesh

from catwarp.capabilities import TiledTerrain

_PRIMITIVES = {int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_SPHERE), int(mujoco.mjtGeom.mjGEOM_BOX)}


def geom_mesh(mjm: mujoco.MjModel, g: int) -> trimesh.Trimesh | None:
  """Mesh of geom g in its own frame (capsules along z, as MuJoCo), or None for planes and others."""
  kind, size = mjm.geom_type[g], mjm.geom_size[g]
  if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
    mesh = trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=[8, 8])
    mesh.apply_translation(-mesh.bounds.mean(0))  # centre it whatever trimesh's convention
    return mesh
  if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
    return trimesh.creation.icosphere(subdivisions=1, radius=size[0])
  if kind == mujoco.mjtGeom.mjGEOM_BOX:
    return trimesh.creation.box(extents=2 * size)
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


def mats_to_wxyz(mats: np.ndarray) -> np.ndarray:
  """(n, 3, 3) rotation matrices -> (n, 4) unit quaternions (w, x, y, z)."""
  out = np.empty((mats.shape[0], 4))
  for i, m in enumerate(mats):
    mujoco.mju_mat2Quat(out[i], np.ascontiguousarray(m, dtype=np.float64).reshape(9))
  return out


class RolloutViewer:
  """Shows `nshow` worlds of an env side by side (`spacing` m apart along y) in a viser scene."""

  def __init__(self, env, nshow: int = 4, spacing: float = 1.5, host: str = "0.0.0.0", port: int = 8080):
    import viser

    mjm = env.mjm
    self.terrain = isinstance(env.task, TiledTerrain)  # worlds walk on tiles of their own: drawn where they are
    self.env, self.nshow, self.spacing = env, min(nshow, env.nworld), 0.0 if self.terrain else spacing
    self.server = viser.ViserServer(host=host, port=port, verbose=False)
    if not self.terrain:
      self.server.scene.add_grid("/ground", width=20, height=20, cell_size=0.5)
    static = mjm.geom_bodyid == 0
    self.statics = []  # the world body's geoms, once: heightfield tiles, border boxes
    for g in np.flatnonzero(static):
      kind = int(mjm.geom_type[g])
      mesh = hfield_mesh(mjm, g) if kind == mujoco.mjtGeom.mjGEOM_HFIELD else geom_mesh(mjm, g)
      if mesh is None:
        continue
      color = tuple(int(255 * c) for c in mjm.geom_rgba[g][:3])
      wxyz = tuple(float(q) for q in mjm.geom_quat[g])
      self.statics.append(
        self.server.scene.add_mesh_simple(
          f"/static/geom{g}", mesh.vertices, mesh.faces, color=color, position=tuple(mjm.geom_pos[g]), wxyz=wxyz
        )
      )
    self.geoms = [g for g in range(mjm.ngeom) if int(mjm.geom_type[g]) in _PRIMITIVES and not static[g]]
    self.handles = []
    for w in range(self.nshow):
      row = []
      for g in self.geoms:
        mesh = geom_mesh(mjm, g)
        color = tuple(int(255 * c) for c in mjm.geom_rgba[g][:3])
        row.append(self.server.scene.add_mesh_simple(f"/world{w}/geom{g}", mesh.vertices, mesh.faces, color=color))
      self.handles.append(row)
    self.update()

  def offsets(self) -> np.ndarray:
    """(nshow, 3) display offsets of the shown worlds."""
    return np.stack([np.array([0.0, w * self.spacing, 0.0]) for w in range(self.nshow)])

  def update(self) -> None:
    """Copy the shown worlds' geom poses from the device and move the meshes."""
    d = self.env.d
    xpos = d.geom_xpos.numpy()[: self.nshow, self.geoms]
    xmat = d.geom_xmat.numpy()[: self.nshow, self.geoms]
    offsets = self.offsets()
    with self.server.atomic():
      for w in range(self.nshow):
        quats = mats_to_wxyz(xmat[w])
        for k, h in enumerate(self.handles[w]):
          h.position = xpos[w, k] + offsets[w]
          h.wxyz = quats[k]

  def run(self, policy, seconds: float | None = None, realtime: bool = True) -> None:
    """Step the env with the policy's mean action and refresh the scene (forever if seconds is None)."""
    import torch

    obs = self.env.view("obs")
    t0 = time.perf_counter()
    step = 0
    while seconds is None or step * self.env.policy_dt < seconds:
      with torch.no_grad():
        self.env.step(policy.mu(obs))
      self.update()
      step += 1
      if realtime:
        time.sleep(max(0.0, t0 + step * self.env.policy_dt - time.perf_counter()))

  def close(self) -> None:
    self.server.stop()
