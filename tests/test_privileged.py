"""The critic's privileged inputs of paper Table II (kernels/privileged.py) against numpy on
hand-made inputs, and on a standing G1 on the terrain: its feet carry its weight."""

import numpy as np
import torch
import warp as wp

from catwarp.kernels import feet as feet_k
from catwarp.kernels import ground as ground_k
from catwarp.kernels import privileged as priv_k
from catwarp.kernels.layout import layout_of
from tests.helpers import SMALL, launch


def test_a_foot_gets_the_grounds_force_on_it_whichever_side_of_the_pair_it_is():
  # geoms: 0 the ground, 1 and 2 foot 0's spheres, 3 foot 1's, 4 a shin (no foot)
  geom_foot = wp.array(np.array([-1, 0, 0, 1, -1], np.int32), dtype=int)
  geom_ground = wp.array(np.array([1, 0, 0, 0, 0], np.int32), dtype=int)
  pairs = np.array([[0, 1], [2, 0], [3, 0], [0, 4], [1, 3], [0, 3]], np.int32)  # the last: beyond nacon
  worlds = np.array([0, 0, 1, 1, 0, 1], np.int32)
  forces = np.zeros((6, 6), np.float32)
  forces[:, :3] = [
    [1, 2, 30],
    [0, 0, -20],
    [5, 0, -40],
    [0, 0, 9],
    [7, 7, 7],
    [100, 100, 100],
  ]  # on geom 1 of each pair
  out = wp.zeros((2, 2), dtype=wp.vec3)
  launch(priv_k.foot_force_kernel, 6, [geom_foot, geom_ground, wp.array([5], dtype=int), wp.array(pairs, dtype=wp.vec2i),
                                       wp.array(worlds, dtype=int), wp.array(forces, dtype=wp.spatial_vector), out])  # fmt: skip
  want = np.zeros((2, 2, 3))
  want[0, 0] = [1, 2, 30] + np.array([0, 0, 20])  # the foot as geom 1: +f; as geom 0: -f
  want[1, 1] = [-5, 0, 40]
  np.testing.assert_allclose(out.numpy(), want)  # the shin's contact, foot on foot and pool slots past nacon: none


def test_the_feet_blocks_friction_and_base_height_against_numpy():
  n, nf = 2, 2
  layout = layout_of(("x", 1), ("friction", 1), ("base_height", 1), ("foot_force", 6), ("foot_swing_time", 2),
                     ("foot_height", 2), ("foot_last_apex", 2))  # fmt: skip
  offsets = layout.offsets(priv_k.FeetPrivilegedOffsets, partial=True)
  rng = np.random.default_rng(0)
  yaw = np.array([0.3, -2.0])
  qpos = np.zeros((n, 7), np.float32)
  qpos[:, :3] = [[0.5, 0.2, 0.8], [-1.0, 3.0, 0.7]]
  qpos[:, 3], qpos[:, 6] = np.cos(yaw / 2), np.sin(yaw / 2)
  feet = feet_k.feet_state(n, nf, device="cpu")
  for name in ("swing_time", "height", "last_apex"):
    getattr(feet, name).assign(rng.uniform(0, 1, (n, nf)).astype(np.float32))
  force = rng.normal(0, 50, (n, nf, 3)).astype(np.float32)
  friction = np.ones((n, 4, 3), np.float32)
  friction[:, 2, 0] = [0.6, 1.1]  # the ground geom's, per world
  out = wp.zeros((n, layout.size), dtype=float)
  launch(priv_k.feet_privileged_kernel, n, [ground_k.flat_ground(0.1), 2, wp.array(friction, dtype=wp.vec3), 0,
                                            wp.array(qpos, dtype=float), wp.zeros(n, dtype=int),
                                            wp.array(force, dtype=wp.vec3), feet, offsets, out])  # fmt: skip
  got = out.numpy()
  np.testing.assert_allclose(got[:, layout["friction"]].ravel(), [0.6, 1.1])
  np.testing.assert_allclose(got[:, layout["base_height"]].ravel(), qpos[:, 2] - 0.1, atol=1e-6)
  for w in range(n):
    c, s = np.cos(yaw[w]), np.sin(yaw[w])
    heading = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])  # world -> the base's heading frame
    np.testing.assert_allclose(got[w, layout["foot_force"]].reshape(nf, 3), force[w] @ heading.T, rtol=1e-5, atol=1e-4)
  for block, name in (("foot_swing_time", "swing_time"), ("foot_height", "height"), ("foot_last_apex", "last_apex")):
    np.testing.assert_allclose(got[:, layout[block]], getattr(feet, name).numpy())
  # the reset pass: only world 1 (reset), its forces 0; world 0 keeps what the full pass wrote
  launch(priv_k.feet_privileged_kernel, n, [ground_k.flat_ground(0.1), 2, wp.array(friction, dtype=wp.vec3), 1,
                                            wp.array(qpos, dtype=float), wp.array(np.array([0, 1], np.int32), dtype=int),
                                            wp.array(force, dtype=wp.vec3), feet, offsets, out])  # fmt: skip
  again = out.numpy()
  np.testing.assert_array_equal(again[0], got[0])
  assert np.all(again[1, layout["foot_force"]] == 0) and again[1, layout["friction"]][0] == np.float32(1.1)


def test_a_standing_g1_on_the_terrain_stands_on_its_feet_in_the_critics_eyes():
  """After 0.4 s standing (zero actions), the vertical foot forces add up to the robot's weight
  (its randomised base mass included) within 3 %, the friction is the world's drawn one, and the
  feet's blocks are the FeetState's."""
  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.tasks import make_task
  from catwarp.terrain import TerrainConfig

  terrain = TerrainConfig(**{**SMALL, "kinds": ("slope", "checker"), "levels": 2, "tile_size": 4.0, "platform": 0.5})
  task = make_task("g1-rough", terrain=terrain)
  env = Env(task, EnvConfig(nworld=3, device="cpu", seed=2))
  for _ in range(20):
    env.step(torch.zeros((3, task.num_actions)))
  critic, L = env.view("critic_obs").numpy(), task.critic_layout
  weight = 9.81 * (env.mjm.body_mass.sum() + task.parameters["base_mass_add"])
  fz = critic[:, L["foot_force"]].reshape(3, 2, 3)[:, :, 2].sum(1)
  np.testing.assert_allclose(fz / weight, 1.0, atol=0.03)
  np.testing.assert_allclose(critic[:, L["friction"]].ravel(), task.parameters["friction"], rtol=1e-6)
  np.testing.assert_allclose(critic[:, L["foot_height"]], task.feet.height.numpy())
  np.testing.assert_allclose(critic[:, L["foot_last_apex"]], task.feet.last_apex.numpy())
  assert 0.7 < critic[:, L["base_height"]].min() and critic[:, L["base_height"]].max() < 0.85
