"""g1-rough on Warp's CPU device: the terrain curriculum in a scripted reset."""

import numpy as np
import pytest
import warp as wp

from catwarp.terrain import TerrainConfig
from tests.helpers import SMALL


def test_curriculum_moves_worlds_as_specified():
  """A scripted reset of g1-rough: one world walked far (up a level), one barely moved under a 1 m/s
  command (down), one walked far from the last level (to a random level), one was not reset, one
  walked a middling distance (stays). Each reset world spawns on its (level, kind) tile's platform."""
  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.tasks import make_task
  from catwarp.tasks.rough import CurriculumConfig

  terrain = TerrainConfig(**{**SMALL, "kinds": ("flat", "slope"), "tile_size": 4.0, "platform": 1.0})
  task = make_task("g1-rough", terrain=terrain, curriculum=CurriculumConfig(max_init_level=0))
  n = 6
  env = Env(task, EnvConfig(nworld=n, device="cpu", seed=3))
  assert task.level.numpy().tolist() == [0] * n  # max_init_level 0
  assert task.world_kind.numpy().tolist() == [0, 1, 0, 1, 0, 1]
  levels = np.array([0, 1, 2, 1, 1, 2], np.int32)
  origin = task.grid.tile_centres()[levels * 2 + task.world_kind.numpy()]
  walked = np.array([2.5, 0.1, 2.5, 2.5, 1.5, 2.5])  # m from the spawn origin, along x
  qpos = env.d.qpos.numpy()
  qpos[:, 0], qpos[:, 1] = origin[:, 0] + walked, origin[:, 1]
  env.d.qpos.assign(qpos)
  task.level.assign(levels)
  task.spawn_origin.assign(origin.astype(np.float32))
  task.walk_steps.assign(np.full(n, 100, np.int32))  # 2 s at 50 Hz
  task.command.assign(np.tile(np.array([[1.0, 0.0, 0.0]], np.float32), (n, 1)))  # 2 m wanted
  mask = np.array([1, 1, 1, 0, 1, 1], np.int32)
  with env.scoped():
    task.reset(env.io, wp.array(mask, dtype=int))
  new = task.level.numpy()
  assert new[0] == 1  # past 0.5 x 4 m: up
  assert new[1] == 0  # 0.1 m < 0.5 x 2 m: down
  assert 0 <= new[2] <= 2  # past the last level: a random one
  assert new[3] == 1  # not reset
  assert new[4] == 1  # 1.5 m: neither
  assert new[5] in (0, 1, 2)
  assert task.walk_steps.numpy().tolist() == [0, 0, 0, 100, 0, 0]
  spawn, centres = task.spawn_origin.numpy(), task.grid.tile_centres()
  for w in np.flatnonzero(mask):
    c = centres[new[w] * 2 + w % 2]
    assert np.all(np.abs(spawn[w] - c) <= 0.4 * terrain.platform + 1e-6), (w, spawn[w], c)
  np.testing.assert_allclose(spawn[3], origin[3], atol=1e-6)  # untouched
  # the reset robots stand above their new tile: the keyframe height over the ground there
  q = env.d.qpos.numpy()
  assert np.all(q[mask == 1, 2] > 0.5)


def test_actor_gets_noise_and_the_critic_a_clean_copy_velocity_and_height_scan():
  """critic_obs = [the actor's inputs noise-free | base-frame linear velocity | height scan]; obs
  differs from the first block by at most each term's noise scale, and only in the noisy terms."""
  import torch

  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.kernels import ground as ground_k
  from catwarp.tasks import make_task
  from catwarp.tasks.rough import ObservationConfig

  terrain = TerrainConfig(**{**SMALL, "kinds": ("slope", "checker"), "levels": 2, "tile_size": 4.0, "platform": 0.5})
  obs_cfg = ObservationConfig(scan_size=(0.8, 0.4), scan_resolution=0.2)
  task = make_task("g1-rough", terrain=terrain, observation=obs_cfg)
  n = 4
  env = Env(task, EnvConfig(nworld=n, device="cpu", seed=2))
  for _ in range(3):
    env.step(torch.zeros((n, task.num_actions)))
  nobs, scan = task.num_obs, obs_cfg.scan_points()
  assert scan.shape == (5 * 3, 2) and task.num_critic_obs == nobs + 3 + 15 + 14  # + Table II's other 14 (G1)
  obs, critic = env.view("obs").numpy(), env.view("critic_obs").numpy()
  diff = np.abs(obs - critic[:, :nobs])
  scale = task.noise_scale_np
  assert np.all(diff <= scale[None] + 1e-6) and np.all(diff[:, scale == 0] == 0)
  assert np.all(diff[:, scale > 0].max(0) > 0)  # every noisy column got noise
  q, qd = env.d.qpos.numpy(), env.d.qvel.numpy()
  for w in range(n):
    qw, qx, qy, qz = q[w, 3:7]
    R = np.array([
      [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
      [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
      [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)],
    ])  # fmt: skip
    np.testing.assert_allclose(critic[w, nobs : nobs + 3], R.T @ qd[w, :3], atol=1e-4)
    yaw = np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    c, s = np.cos(yaw), np.sin(yaw)
    pts = q[w, :2] + scan @ np.array([[c, s], [-s, c]], np.float32)
    out = wp.zeros(len(pts), dtype=float, device="cpu")
    wp.launch(ground_k.ground_height_kernel, len(pts), inputs=[task.ground, wp.array(pts, dtype=wp.vec2, device="cpu")],
              outputs=[out], device="cpu")  # fmt: skip
    np.testing.assert_allclose(critic[w, task.critic_layout["height_scan"]], q[w, 2] - out.numpy(), atol=1e-4)
  assert np.ptp(critic[:, task.critic_layout["height_scan"]]) > 0.01  # the scan sees the relief


def test_critic_noise_gives_the_critic_the_actors_noisy_inputs():
  """--observation.critic-noise (the paper's baseline critic): the critic's first block is the
  actor's noisy observation itself, drawn as without the option; its privileged columns are kept."""
  import torch

  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.tasks import make_task
  from catwarp.tasks.rough import ObservationConfig

  terrain = TerrainConfig(**{**SMALL, "kinds": ("checker",), "levels": 1, "tile_size": 4.0})
  views = {}
  for noisy in (False, True):
    task = make_task("g1-rough", terrain=terrain, observation=ObservationConfig(critic_noise=noisy))
    env = Env(task, EnvConfig(nworld=3, device="cpu", seed=5))
    for _ in range(3):
      env.step(torch.zeros((3, task.num_actions)))
    views[noisy] = env.view("obs").numpy().copy(), env.view("critic_obs").numpy().copy()
  nobs, scale = task.num_obs, task.noise_scale_np
  (obs0, critic0), (obs1, critic1) = views[False], views[True]
  np.testing.assert_allclose(obs1, obs0, atol=1e-5)  # the same draws on the same states
  np.testing.assert_array_equal(critic1[:, :nobs], obs1)
  assert np.all(np.abs(critic0[:, :nobs] - obs0)[:, scale > 0].max(0) > 0)  # the default critic's copy is clean
  np.testing.assert_allclose(critic1[:, nobs:], critic0[:, nobs:], atol=1e-5)
  with pytest.raises(ValueError, match="--observation.critic-noise needs noise on"):
    ObservationConfig(noise=False, critic_noise=True).validate()


def test_the_actor_can_read_the_base_velocity_with_its_own_noise():
  """--velocity.actor-lin-vel on a terrain task: the actor's observation gets a `lin_vel` block after
  the command, whose clean copy is the critic's privileged v_base and whose noise is
  --observation.lin-vel-noise (and within it); without it the layout is the paper's."""
  import dataclasses

  import mujoco
  import torch

  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.tasks import make_task, task_entry
  from catwarp.tasks.rough import ObservationConfig

  terrain = TerrainConfig(**{**SMALL, "kinds": ("slope",), "levels": 1, "tile_size": 4.0})
  velocity = dataclasses.replace(task_entry("g1-rough").config().velocity, actor_lin_vel=True)
  blind = make_task("g1-rough", terrain=terrain)
  task = make_task("g1-rough", terrain=terrain, velocity=velocity, observation=ObservationConfig(lin_vel_noise=0.3))
  assert "lin_vel" not in blind.obs_layout.slices() and task.num_obs == blind.num_obs + 3
  assert [t.name for t in task.obs_layout.terms][-2:] == ["command", "lin_vel"]
  cols = task.obs_layout["lin_vel"]
  assert cols.stop == task.num_obs and np.all(task.noise_scale_np[cols] == np.float32(0.3))
  n = 8
  env = Env(task, EnvConfig(nworld=n, device="cpu", seed=4))
  for _ in range(4):
    env.step(torch.from_numpy(np.random.default_rng(0).normal(0, 0.5, (n, task.num_actions)).astype(np.float32)))
  obs, critic = env.view("obs").numpy(), env.view("critic_obs").numpy()
  clean = critic[:, cols]
  np.testing.assert_allclose(clean, critic[:, task.critic_layout["base_lin_vel"]])
  q, qd = env.d.qpos.numpy(), env.d.qvel.numpy()
  for w in range(n):  # against numpy: R^T v, R the base's rotation matrix
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q[w, 3:7].astype(np.float64))
    np.testing.assert_allclose(clean[w], R.reshape(3, 3).T @ qd[w, :3], atol=1e-4)
  assert np.abs(clean).max() > 0.05  # moving
  diff = obs[:, cols] - clean
  assert np.all(np.abs(diff) <= 0.3 + 1e-6) and np.abs(diff).max() > 0.1  # uniform in +-0.3
  with pytest.raises(ValueError, match="--observation.lin-vel-noise must be >= 0"):
    ObservationConfig(lin_vel_noise=-0.1).validate()


def test_noise_and_privileged_inputs_can_be_turned_off():
  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.tasks import make_task
  from catwarp.tasks.rough import ObservationConfig

  terrain = TerrainConfig(**{**SMALL, "kinds": ("flat",), "levels": 1})
  task = make_task("g1-rough", terrain=terrain, observation=ObservationConfig(noise=False, privileged=False))
  env = Env(task, EnvConfig(nworld=2, device="cpu", seed=0, graph=False))
  assert task.num_critic_obs == task.num_obs and env.critic_obs is env.obs  # one buffer, as on flat ground


def test_contact_overflow_on_terrain_is_caught():
  """Feet on a heightfield make several contacts each: with a contact pool far too small for them,
  every world's overflow is counted (Stat.OVERFLOW_WORLDS) and the world reset, not silently
  truncated; with g1-rough's default pool, nothing overflows on the same ground."""
  import torch

  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.kernels.mdp import Stat
  from catwarp.tasks import make_task

  terrain = TerrainConfig(**{**SMALL, "kinds": ("checker",), "levels": 1, "tile_size": 4.0, "platform": 0.0})
  counts = {}
  for nconmax in (1, None):
    env = Env(make_task("g1-rough", terrain=terrain), EnvConfig(nworld=3, device="cpu", seed=0, nconmax=nconmax))
    for _ in range(4):
      env.step(torch.zeros((3, 12)))
    stats, _ = env.pop_stats()  # summed over the worlds
    counts[nconmax] = stats[Stat.OVERFLOW_WORLDS]
    steps = stats[Stat.STEPS]
  assert counts[1] == steps == 12  # every world-step overflowed and was counted
  assert counts[None] == 0


def test_the_deepest_stairs_pit_fits_g1_roughs_contact_pool_with_and_without_arms():
  """In the last level's stairs_up pit (1.5 m deep) the whole robot lies inside the tile's bounding
  box, so the broadphase pairs each of its colliders with the tile, and MuJoCo-Warp keeps those
  candidate pairs in the contact pool too (nconmax a world, shared by the worlds). The pool follows
  the robot's colliders (pool_for): g1-rough's G1 without its arms' colliders (24) gets 32 a world
  and makes 23 pairs there; with them (40) it gets 48 and makes 39, which overflowed a pool of 32
  (every such world ended as a fall). Every world of an evaluation on that tile alone fits."""
  import torch

  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.kernels.mdp import Stat
  from catwarp.robots.g1 import G1Options
  from catwarp.tasks import make_task

  n = 2
  for arms, pool, deep in ((False, 32, 20), (True, 48, 32)):
    task = make_task("g1-rough", robot=G1Options(iterations=8, arm_contacts=arms))
    env = Env(task, EnvConfig(nworld=n, device="cpu", seed=0))
    assert task.nconmax == pool and env.d.naconmax == pool * n
    g = task.grid
    task.set_tiles(env.io, np.full(n, g.nrow - 1), np.full(n, g.cfg.kinds.index("stairs_up")))
    env.reset()
    env.pop_stats()
    for _ in range(3):
      env.step(torch.zeros((n, task.num_actions)))
    stats, _ = env.pop_stats()
    pairs = int(env.d.ncollision.numpy()[0])
    assert pairs > deep * n, (arms, pairs)  # the deep case: nearly every collider pairs with the tile
    assert pairs <= env.d.naconmax and stats[Stat.OVERFLOW_WORLDS] == 0, (arms, pairs, env.d.naconmax)


def test_the_constraint_rows_follow_the_feet_colliders():
  """rows_for: 2 contacts for each collider on the feet, at 2 (condim - 1) rows in a pyramidal cone
  and condim in an elliptic one, 32 more, rounded up to 32 and never below the task's default; the
  other bodies' colliders and the feet's inert geoms do not count."""
  import mujoco

  from catwarp.tasks.rough import rows_for

  def model(nsole: int, condim: int = 3, cone=mujoco.mjtCone.mjCONE_PYRAMIDAL) -> mujoco.MjModel:
    spec = mujoco.MjSpec()
    spec.option.cone = cone
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1])
    body = spec.worldbody.add_body(name="foot")
    body.add_freejoint()
    for i in range(nsole):
      body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.02, 0, 0], pos=[0.05 * i, 0, 0], condim=condim)
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.1, 0.05, 0.01], contype=0, conaffinity=0)
    shin = body.add_body(name="shin", pos=[0, 0, 0.3])
    for i in range(10):
      shin.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.02, 0, 0], pos=[0, 0, 0.05 * i])
    return spec.compile()

  assert rows_for(model(8), ("foot",), 128) == 128  # 2 x 8 x 4 + 32 = 96: the default stands
  assert rows_for(model(20), ("foot",), 128) == 192  # 2 x 20 x 4 + 32
  assert rows_for(model(20), ("foot",), 256) == 256
  assert rows_for(model(20, condim=1), ("foot",), 8) == 32 + 64  # a frictionless contact: 1 row
  assert rows_for(model(20, cone=mujoco.mjtCone.mjCONE_ELLIPTIC), ("foot",), 8) == 160  # 2 x 20 x 3 + 32
  assert rows_for(model(20), ("shin",), 8) == 128  # only the named bodies count: 2 x 10 x 4 + 32 = 112
  assert rows_for(model(20), ("foot", "shin"), 8) == 288  # 2 x 30 x 4 + 32 = 272


def test_g1_roughs_rows_grow_with_its_sole_spheres():
  """g1-rough's G1 keeps 128 rows a world with its 2 sole spheres a side and gets 192 with 5 (its
  20 sole colliders at 2 contacts of 4 rows); the contact pool counts the extra colliders too."""
  from catwarp.robots.g1 import G1Options
  from catwarp.tasks import make_task

  for spheres, rows, pool in ((2, 128, 32), (5, 192, 48)):
    task = make_task("g1-rough", robot=G1Options(iterations=8, arm_contacts=False, sole_spheres=spheres))
    task.build_model()
    assert (task.njmax, task.nconmax) == (rows, pool), spheres


def test_a_stored_config_keeps_an_old_checkpoints_arms_and_a_missing_section_takes_the_tasks_default():
  """config_from_dict on g1-rough: a section missing (or empty, as a sidecar stores one) is the task's
  default, whose G1 has 8 iterations and no arm colliders; a stored robot section from before
  arm_contacts keeps the arms it was trained with; replaced fields go over either."""
  from catwarp.tasks import task_entry

  entry = task_entry("g1-rough")
  for stored in ({}, {"robot": {}}):
    cfg = entry.config_from_dict(stored)
    assert (cfg.robot.iterations, cfg.robot.arm_contacts) == (8, False)
    assert cfg.terrain.fine_kinds == ("stairs_down", "stairs_up")
  old = entry.config_from_dict({"robot": {"iterations": 8, "timestep": 0.005, "floor": True}})
  assert (old.robot.iterations, old.robot.arm_contacts) == (8, True)
  meshes = entry.config_from_dict({}, robot={"collision": "meshes"})
  assert (meshes.robot.collision, meshes.robot.iterations, meshes.robot.arm_contacts) == ("meshes", 8, False)
  with pytest.raises(TypeError):
    entry.config_from_dict({"robot": {"arms": False}})


def test_the_contact_pool_follows_the_robots_colliders():
  """pool_for: a candidate pair for each robot collider, 8 more, rounded up to a multiple of 8; the
  world body's geoms (the terrain) do not count, nor do geoms that collide with nothing."""
  import mujoco

  from catwarp.tasks.rough import pool_for

  def model(ncollider: int, inert: int = 0) -> mujoco.MjModel:
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1])
    body = spec.worldbody.add_body(name="robot")
    body.add_freejoint()
    for i in range(ncollider + inert):
      body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.05, 0, 0], pos=[0.1 * i, 0, 0],
                    contype=0, conaffinity=int(i < ncollider))  # fmt: skip
    return spec.compile()

  assert [pool_for(model(k)) for k in (1, 8, 16, 24, 25, 40)] == [16, 16, 24, 32, 40, 48]
  assert pool_for(model(4, inert=6)) == 16


def test_the_level_distribution_is_logged_as_metrics():
  """terrain_share_L* (not printed in the console line) are the shares of world-steps on each
  level: they sum to 1 and follow the levels the worlds are on; terrain_level is their mean."""
  import torch

  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.kernels.mdp import Stat
  from catwarp.tasks import make_task
  from catwarp.tasks.rough import CurriculumConfig

  terrain = TerrainConfig(**{**SMALL, "kinds": ("flat", "checker"), "levels": 3, "tile_size": 4.0})
  task = make_task("g1-rough", terrain=terrain, curriculum=CurriculumConfig(max_init_level=2))
  env = Env(task, EnvConfig(nworld=7, device="cpu", seed=4, graph=False, stagger_episodes=False))
  names = [m.name for m in task.metrics]
  family = ["terrain_share_L0", "terrain_share_L1", "terrain_share_L2", "terrain_level_flat", "terrain_level_checker"]
  assert names[-5:] == family
  assert not any(m.console for m in task.metrics[-5:]) and all(m.console for m in task.metrics[:-5])

  def measure():
    env.pop_stats()
    levels, kinds = task.level.numpy().copy(), task.world_kind.numpy().copy()
    for _ in range(3):
      env.step(torch.zeros((7, 12)))
    stats, _ = env.pop_stats()
    return levels, kinds, {n: stats[Stat.SIZE + j] / stats[Stat.STEPS] for j, n in enumerate(names)}

  levels, kinds, mean = measure()
  assert kinds.tolist() == [0, 1, 0, 1, 0, 1, 0]  # 4 flat worlds, 3 checker ones: the weights differ
  shares = np.array([mean[f"terrain_share_L{k}"] for k in range(3)])
  np.testing.assert_allclose(shares, np.bincount(levels, minlength=3) / 7, atol=1e-6)  # no reset in 3 steps
  assert mean["terrain_level"] == pytest.approx(float(levels.mean()), abs=1e-6)
  for k, kind in enumerate(("flat", "checker")):
    assert mean[f"terrain_level_{kind}"] == pytest.approx(float(levels[kinds == k].mean()), abs=1e-5)
  # the suite's tiles: all on checker but one; a kind with no world reads 0, not a division by 0
  task.set_tiles(env.io, np.array([2, 1, 0, 2, 1, 0, 2]), np.array([1, 1, 1, 1, 1, 1, 1]))
  env.reset()
  levels, kinds, mean = measure()
  assert kinds.tolist() == [1] * 7 and mean["terrain_level_flat"] == 0.0
  assert mean["terrain_level_checker"] == pytest.approx(float(levels.mean()), abs=1e-5) == pytest.approx(8 / 7)


def test_curriculum_state_restores_world_for_world_or_per_kind():
  """restore_curriculum_state: the same worlds take the saved levels one for one; another world
  count draws each world's level from the saved worlds of its kind; levels past the grid clip."""
  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.tasks import make_task
  from catwarp.tasks.rough import CurriculumConfig

  def env_of(n, levels=3):
    terrain = TerrainConfig(**{**SMALL, "kinds": ("flat", "checker"), "levels": levels})
    task = make_task("g1-rough", terrain=terrain, curriculum=CurriculumConfig(max_init_level=0))
    return Env(task, EnvConfig(nworld=n, device="cpu", seed=1, graph=False)), task

  env, task = env_of(6)
  task.level.assign(np.array([2, 0, 1, 0, 2, 0], np.int32))  # kind 0 (flat) on 2, 1, 2; checker on 0
  state = task.curriculum_state(env.io)
  assert state["level"].tolist() == [2, 0, 1, 0, 2, 0] and state["kind"].tolist() == [0, 1, 0, 1, 0, 1]
  assert state["kind_names"].tolist() == ["flat", "checker"]
  env2, task2 = env_of(6)
  assert "world for world" in task2.restore_curriculum_state(env2.io, state)
  assert task2.level.numpy().tolist() == [2, 0, 1, 0, 2, 0]
  env3, task3 = env_of(9)
  assert "drawn per kind from the checkpoint's 6 worlds" in task3.restore_curriculum_state(env3.io, state)
  level, kind = task3.level.numpy(), task3.world_kind.numpy()
  assert set(level[kind == 0]) <= {1, 2} and set(level[kind == 1]) == {0}
  env4, task4 = env_of(9, levels=2)  # a grid of two levels: level 2 is clipped to 1
  task4.restore_curriculum_state(env4.io, state)
  assert task4.level.numpy()[task4.world_kind.numpy() == 0].tolist() == [1] * 5
  # kinds are matched by name: a grid of (checker, slope) takes checker's saved levels in its
  # column 0 and leaves slope, which no saved world walked, on its fresh level 0
  terrain = TerrainConfig(**{**SMALL, "kinds": ("checker", "slope"), "levels": 3})
  task5 = make_task("g1-rough", terrain=terrain, curriculum=CurriculumConfig(max_init_level=0))
  env5 = Env(task5, EnvConfig(nworld=6, device="cpu", seed=1, graph=False))
  assert "drawn per kind" in task5.restore_curriculum_state(env5.io, state)
  assert task5.level.numpy().tolist() == [0] * 6
  state["level"] = np.array([0, 2, 0, 2, 0, 2], np.int32)  # checker's worlds on 2
  task5.restore_curriculum_state(env5.io, state)
  assert task5.level.numpy().tolist() == [2, 0, 2, 0, 2, 0]


def test_a_resume_without_its_state_file_keeps_the_terrain_levels(tmp_path, capsys, monkeypatch):
  """A run resumed from model.pt alone (what a GPU lease brings back) starts fresh worlds on the
  checkpoint's terrain levels, each world spawned on its level's tile, and says so."""
  import torch

  from catwarp.cli import main

  tiny = ["--env.nworld", "4", "--env.device", "cpu", "--ppo.horizon", "4", "--ppo.minibatch-size", "8", "--ppo.epochs", "1",
          "--ppo.actor-hidden", "16", "--ppo.critic-hidden", "16", "--run.no-console", "--terrain.kinds", "flat", "slope",
          "--terrain.levels", "3", "--terrain.tile-size", "2.0", "--terrain.platform", "0.5", "--terrain.border", "1.0",
          "--curriculum.max-init-level", "0"]  # fmt: skip
  run = tmp_path / "run"
  assert (
    main(
      ["train", "g1-rough", *tiny, "--run.max-iterations", "1", "--run.log-dir", str(tmp_path), "--run.run-name", "run"]
    )
    == 0
  )
  payload = torch.load(run / "model.pt", weights_only=False)
  assert payload["curriculum"]["kind"].tolist() == [0, 1, 0, 1]
  payload["curriculum"]["level"] = np.array([2, 1, 2, 1], np.int32)  # as if the run had climbed
  torch.save(payload, run / "model.pt")
  (run / "state.pt").unlink()

  from catwarp.runner import Runner

  seen = {}
  original = Runner._resume_state

  def spy(self, source, iteration, curriculum):
    original(self, source, iteration, curriculum)
    t = self.env.task
    seen["level"] = t.level.numpy().tolist()
    centre = t.grid.tile_centres()[t.level.numpy() * t.grid.ncol + t.world_kind.numpy()]
    seen["offset"] = np.abs(self.env.d.qpos.numpy()[:, :2] - centre).max()

  monkeypatch.setattr(Runner, "_resume_state", spy)
  assert main(["train", "--run.resume", str(run), "--run.max-iterations", "2"]) == 0
  err = capsys.readouterr().err
  assert "resuming with fresh worlds: no state.pt beside the checkpoint; terrain levels restored world for world" in err
  assert seen["level"] == [2, 1, 2, 1] and seen["offset"] <= 0.4 * 0.5 + 1e-4  # on its tile's platform
  # with its state.pt now, a resume that names other kind shares does not take the old kinds back
  assert (run / "state.pt").is_file()
  assert (
    main(["train", "--run.resume", str(run), "--run.max-iterations", "3", "--curriculum.kind-shares", "1", "3"]) == 0
  )
  err = capsys.readouterr().err
  assert "its task.world_kind is of other options than this run's (--curriculum.kind-shares)" in err
  assert "terrain levels restored drawn per kind" in err
  assert torch.load(run / "model.pt", weights_only=False)["curriculum"]["kind"].tolist() == [0, 1, 1, 1]


def test_kind_shares_put_that_share_of_the_worlds_on_each_kind():
  """--curriculum.kind-shares: counts by largest remainder summing to nworld, equal shares as before
  (world i on kind i mod ncol); a share per kind is required, and the kind metric still averages each
  kind's own worlds."""
  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.tasks import make_task
  from catwarp.tasks.rough import CurriculumConfig, kind_columns

  assert kind_columns(5, 2).tolist() == [0, 1, 0, 1, 0]
  assert np.bincount(kind_columns(4096, 7, (1, 1, 1, 1, 2, 2, 1)), minlength=7).tolist() == [455] * 4 + [
    911,
    910,
    455,
  ]  # 455.1 / 910.2: the 1 left over to the largest rest
  assert kind_columns(7, 3, (1.0, 0.0, 2.5)).tolist() == [0, 0, 2, 2, 2, 2, 2]  # 2.0 and 5.0 exactly
  assert kind_columns(3, 2, (1, 1)).tolist() == [0, 0, 1]  # 1.5 each: the tie to the first column
  terrain = TerrainConfig(**{**SMALL, "kinds": ("flat", "slope"), "tile_size": 4.0, "platform": 1.0})
  task = make_task("g1-rough", terrain=terrain, curriculum=CurriculumConfig(kind_shares=(1.0, 3.0)))
  Env(task, EnvConfig(nworld=8, device="cpu", seed=3))
  assert task.world_kind.numpy().tolist() == [0, 0, 1, 1, 1, 1, 1, 1]
  np.testing.assert_allclose(task.kind_weight.numpy(), [8 / 2, 8 / 6])
  for shares, rule in [((1.0,), "must give one share per --terrain.kinds entry (flat, slope)"),
                       ((1.0, -1.0), "must be >= 0 each, with a positive sum"), ((0.0, 0.0), "must be >= 0 each, with a positive sum")]:  # fmt: skip
    with pytest.raises(ValueError, match=r"--curriculum.kind-shares " + rule.replace("(", r"\(").replace(")", r"\)")):
      make_task("g1-rough", terrain=terrain, curriculum=CurriculumConfig(kind_shares=shares))


def test_free_kind_constraints_kernel_clamps_the_listed_columns_on_free_kinds():
  """kernels/curriculum.free_kind_constraints_kernel against numpy: worlds on a free kind get
  c = min(c, 0) in the listed columns, every other entry is untouched."""
  from catwarp.kernels import curriculum as curriculum_k

  rng = np.random.default_rng(0)
  c = rng.normal(size=(4, 5)).astype(np.float32)
  kinds, free, cols = np.array([0, 1, 2, 1], np.int32), np.array([0, 1, 0], np.int32), np.array([1, 3], np.int32)
  got = wp.array(c, dtype=float)
  wp.launch(
    curriculum_k.free_kind_constraints_kernel,
    (4, 2),
    inputs=[wp.array(kinds, dtype=int), wp.array(free, dtype=int), wp.array(cols, dtype=int), got],
    device="cpu",
  )
  want = c.copy()
  for w in range(4):
    if free[kinds[w]]:
      want[w, cols] = np.minimum(want[w, cols], 0.0)
  np.testing.assert_array_equal(got.numpy(), want)
  assert (want != c).any()  # the draw has a positive entry to clamp


def test_style_constraints_are_kept_off_the_free_kinds():
  """--style.free-kinds stairs_up: after a step of flailing robots, the worlds on stairs_up have no
  style constraint violated (Table I's waist orientation and height, gait, clearance, tilt) while
  those on flat ground do, and their other constraints are computed as before; a kind that is not
  in --terrain.kinds is one line naming the option."""
  import torch

  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.tasks import make_task
  from catwarp.tasks.rough import STYLE_TERMS, StyleConfig

  terrain = TerrainConfig(**{**SMALL, "kinds": ("flat", "stairs_up")})
  n = 8

  def stepped(style):
    env = Env(make_task("g1-rough", terrain=terrain, style=style), EnvConfig(nworld=n, device="cpu", seed=5))
    gen = torch.Generator().manual_seed(0)
    for _ in range(5):
      env.step(2.0 * torch.randn((n, env.task.num_actions), generator=gen))
    return env, env.view("c").clone()

  env, c = stepped(StyleConfig(free_kinds=("stairs_up",)))
  _, c_all = stepped(StyleConfig())
  on_free = env.task.world_kind.numpy() == 1
  cols = [i for t in STYLE_TERMS for i in range(env.task.layout[t].start, env.task.layout[t].stop)]
  other = [i for i in range(c.shape[1]) if i not in cols]
  assert len(cols) == 1 + 1 + 3 * 2
  assert (c[on_free][:, cols] <= 0).all() and (c_all[on_free][:, cols] > 0).any()
  torch.testing.assert_close(c[~on_free], c_all[~on_free])
  torch.testing.assert_close(c[on_free][:, other], c_all[on_free][:, other])
  with pytest.raises(ValueError, match=r"--style.free-kinds must name --terrain.kinds entries \(flat, stairs_up\)"):
    make_task("g1-rough", terrain=terrain, style=StyleConfig(free_kinds=("slope",)))
  with pytest.raises(ValueError, match=r"--style.free-kinds must be distinct"):
    make_task("g1-rough", terrain=terrain, style=StyleConfig(free_kinds=("stairs_up", "stairs_up")))


def test_sort_broadphase_finds_the_same_contacts_as_nxn():
  """--env.broadphase sap_tile / sap_segmented (a throughput lever for the 70-tile grid) is applied
  to the model and, from one state, finds the same contacts as the nxn broadphase put_model picks."""
  import mujoco_warp as mjw

  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.tasks import make_task

  terrain = TerrainConfig(**{**SMALL, "kinds": ("slope", "checker"), "levels": 2, "tile_size": 4.0, "platform": 0.5})
  found = {}
  for broadphase in ("auto", "sap_tile", "sap_segmented"):
    env = Env(
      make_task("g1-rough", terrain=terrain),
      EnvConfig(nworld=3, device="cpu", seed=5, graph=False, broadphase=broadphase),
    )
    assert int(env.m.opt.broadphase) == {"auto": 0, "sap_tile": 1, "sap_segmented": 2}[broadphase]
    with env.scoped():
      mjw.forward(env.m, env.d)
    n = int(env.d.nacon.numpy()[0])
    c = env.d.contact
    found[broadphase] = sorted(
      zip(
        c.worldid.numpy()[:n].tolist(),
        map(tuple, c.geom.numpy()[:n].tolist()),
        np.round(c.dist.numpy()[:n], 5).tolist(),
      )
    )
  assert len(found["auto"]) >= 6  # every world stands on its feet's spheres
  assert found["sap_tile"] == found["auto"]
  assert found["sap_segmented"] == found["auto"]
