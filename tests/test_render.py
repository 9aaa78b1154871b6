"""catwarp/render.py: the render-only model that play --video draws, against the simulated model."""

import mujoco
import numpy as np
import pytest

from catwarp.render import COLLIDER_GROUP, body_poses, follow_camera, render_model
from catwarp.scene import quat_to_mat, scene_geometry


def _world_vertices(m: mujoco.MjModel, d: mujoco.MjData, g: int) -> np.ndarray:
  k = m.geom_dataid[g]
  v = m.mesh_vert[m.mesh_vertadr[k] : m.mesh_vertadr[k] + m.mesh_vertnum[k]]
  return v @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]


def test_every_shape_sits_where_its_body_is_in_the_simulated_model():
  """At a moving state, each mesh of the render model, posed by the simulated bodies' poses, lies on
  the scene shape it was made from (body frame to world by the simulated model's kinematics), to
  1e-6 m; with colliders they come in their own group."""
  from catwarp.robots.g1 import G1

  m, visuals = G1.build_model(G1.options()), G1.build_visuals()
  d = mujoco.MjData(m)
  mujoco.mj_resetDataKeyframe(m, d, 0)
  rng = np.random.default_rng(0)
  d.qpos[7:] += rng.normal(0, 0.3, m.nq - 7)
  d.qpos[:3] += [0.4, -0.2, 0.1]
  d.qpos[3:7] = [np.cos(0.3), 0.0, 0.0, np.sin(0.3)]
  mujoco.mj_kinematics(m, d)
  r = render_model(m, visuals, colliders=True)
  assert r.nbody == m.nbody and all(r.body_mocapid[b] >= 0 for b in range(1, r.nbody))
  rd = mujoco.MjData(r)
  pose = body_poses(m, d.qpos[None])[0]
  np.testing.assert_allclose(pose[:, :3], d.xpos[1:])
  rd.mocap_pos[r.body_mocapid[1:]], rd.mocap_quat[r.body_mocapid[1:]] = pose[:, :3], pose[:, 3:]
  mujoco.mj_kinematics(r, rd)
  shapes = [s for s in scene_geometry(m, visuals).shapes]  # render_model's default clustering
  meshes = [g for g in range(r.ngeom) if r.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
  assert len(meshes) == len(shapes)
  for g, s in zip(meshes, shapes):
    want = s.vertices @ quat_to_mat(d.xquat[s.body]).T + d.xpos[s.body]
    got = _world_vertices(r, rd, g)
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, atol=1e-6)
    assert r.geom_group[g] == (0 if s.layer == "visual" else COLLIDER_GROUP)
    assert r.geom_contype[g] == r.geom_conaffinity[g] == 0
  assert {s.layer for s in shapes} == {"visual", "collision"}
  assert COLLIDER_GROUP not in render_model(m, visuals).geom_group  # the colliders only when asked


def test_the_terrain_is_copied_height_for_height():
  from catwarp.tasks import make_task
  from catwarp.terrain import TerrainConfig
  from tests.helpers import SMALL

  m = make_task("g1-rough", terrain=TerrainConfig(kinds=("slope", "stairs_up"), **SMALL)).build_model()
  r = render_model(m, None)
  assert r.nhfield == m.nhfield > 0
  np.testing.assert_array_equal(r.hfield_data, m.hfield_data)
  np.testing.assert_array_equal(r.hfield_size, m.hfield_size)

  def world(model):
    return [(model.geom_type[g], *model.geom_pos[g]) for g in range(model.ngeom) if model.geom_bodyid[g] == 0]

  assert world(r) == world(m)  # every tile and border where the simulation has it
  assert mujoco.mjtGeom.mjGEOM_PLANE not in r.geom_type  # no floor on terrain


def test_the_follow_camera_smooths_the_base_path_as_computed_by_hand():
  base = np.array([[0.0, 0.0, 0.8], [1.0, 0.0, 0.8], [1.0, 2.0, 0.8]])
  a = 1 - np.exp(-0.1 / 0.5)
  first = np.array([0.0, 0.0, 0.8]) + a * (base[1] - [0.0, 0.0, 0.8])
  want = np.array([base[0], first, first + a * (base[2] - first)])
  np.testing.assert_allclose(follow_camera(base, dt=0.1, tau=0.5), want)
  assert follow_camera(base, dt=0.1, tau=1e-9)[2] == pytest.approx(base[2])  # no lag: the base itself
