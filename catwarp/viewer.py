"""Browser viewer of policy rollouts with viser: `catwarp view --checkpoint runs/<run>`.

Each shown world's collision geoms (capsules, spheres, boxes) become viser meshes whose poses are
updated from MuJoCo-Warp's geom_xpos / geom_xmat after every policy step.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np
import trimesh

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

    self.env, self.nshow, self.spacing = env, min(nshow, env.nworld), spacing
    self.server = viser.ViserServer(host=host, port=port, verbose=False)
    self.server.scene.add_grid("/ground", width=20, height=20, cell_size=0.5)
    mjm = env.mjm
    self.geoms = [g for g in range(mjm.ngeom) if int(mjm.geom_type[g]) in _PRIMITIVES]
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
