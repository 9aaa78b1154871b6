"""The box-transport player in MuJoCo C (catwarp/sim2sim_box.py) against MuJoCo-Warp's g1-box: the
same scene at a reset, the same observation on the same state, and the trial's judge."""

import dataclasses
import math

import mujoco
import mujoco_warp as mjw
import numpy as np
import pytest
import torch

from catwarp.config import EnvConfig
from catwarp.env import Env
from catwarp.export import Sidecar, sidecar
from catwarp.sim2sim_box import BoxPlayer, scaled_distance, transport
from catwarp.tasks import make_task, task_entry

TARGETS = np.array([[0.83, math.pi], [3.0, 2.4]], np.float32)  # as trained; a long transport (Fig. 5 rescales it)


@pytest.fixture(scope="module")
def box_env_and_player():
  cfg = task_entry("g1-box").config()
  cfg = dataclasses.replace(cfg, locomotion=dataclasses.replace(cfg.locomotion, yaw_range=0.0, joint_noise=0.0))
  env = Env(make_task("g1-box", cfg), EnvConfig(nworld=2, device="cpu"))
  stored = {name: dataclasses.asdict(getattr(cfg, name)) for name in task_entry("g1-box").sections()}
  player = BoxPlayer(Sidecar(sidecar(env, {"task": "g1-box", "config": stored}, "none")), policy=None)
  env.task.set_targets(env.io, TARGETS)
  env.reset()
  return env, player


def test_a_reset_puts_box_pillars_and_target_where_mujoco_warp_puts_them(box_env_and_player):
  env, player = box_env_and_player
  task = env.task
  qpos, mocap = env.d.qpos.numpy(), env.d.mocap_pos.numpy()
  for w, (distance, bearing) in enumerate(TARGETS):
    player.set_target(float(distance), float(bearing))
    player.reset()
    np.testing.assert_allclose(player.data.qpos, qpos[w], atol=1e-5)  # the robot and the box
    np.testing.assert_allclose(player.data.mocap_pos, mocap[w], atol=1e-5)  # both pillars
    np.testing.assert_allclose(player.target, task.target_pos.numpy()[w], atol=1e-5)
    assert player.start_distance == pytest.approx(float(task.start_distance.numpy()[w]), abs=1e-5)
  with pytest.raises(ValueError, match="--target-distance must be"):
    player.set_target(-1.0)


def test_the_observation_in_mujoco_c_is_mujoco_warps(box_env_and_player):
  """On the same state (random actions for a few steps, then the kinematics brought up to date in
  both), every block of the box policy's input matches MuJoCo-Warp's to 1e-5, Fig. 5's rescaled
  v_B->T of the 3 m transport included."""
  env, player = box_env_and_player
  task = env.task
  rng = np.random.default_rng(2)
  for _ in range(5):
    env.step(torch.from_numpy(rng.normal(0, 0.3, (2, task.num_actions)).astype(np.float32)))
  with env.scoped():
    mjw.kinematics(env.m, env.d)  # the hands' sites at the state itself, as mj_forward puts them
    task.observe(env.io, only_reset=False)
  obs = env.obs.numpy()
  qpos, qvel, mocap = env.d.qpos.numpy(), env.d.qvel.numpy(), env.d.mocap_pos.numpy()
  for w in range(2):
    d = player.data
    d.qpos[:], d.qvel[:], d.mocap_pos[:] = qpos[w], qvel[w], mocap[w]
    mujoco.mj_forward(player.mjm, d)
    player.phase = float(task.phase.numpy()[w])
    player.last_action = env.last_actions.numpy()[w].astype(np.float64)
    player.target = task.target_pos.numpy()[w].astype(np.float64)
    player.start_distance = float(task.start_distance.numpy()[w])
    np.testing.assert_allclose(player.observe(), obs[w], atol=1e-5)
  v = obs[1, task.obs_layout.offset("box_to_target") :][:3]
  d_box = float(np.linalg.norm(player.target - player.box_pos))
  assert np.linalg.norm(v) < d_box - 1.0  # the long transport is seen inside the trained range


def test_fig5_rescaling_keeps_the_ends_and_compresses_the_middle():
  # the G1's numbers (the paper's x 0.75): a 3 m transport, 0.3 m pick-up and 0.45 m drop-off kept
  args = dict(d0=3.0, trained=1.2, keep_near=0.45, keep_far=0.3)
  assert scaled_distance(0.2, **args) == 0.2  # the drop-off: as it is
  assert scaled_distance(2.9, **args) == pytest.approx(2.9 - 1.8)  # the pick-up: shifted by d0 - trained
  assert scaled_distance(0.45, **args) == pytest.approx(0.45) and scaled_distance(2.7, **args) == pytest.approx(0.9)
  assert scaled_distance(1.575, **args) == pytest.approx(0.45 + 1.125 * 0.45 / 2.25)  # linear between
  assert scaled_distance(1.0, 1.1, 1.2, 0.45, 0.3) == 1.0  # a transport within the trained range: unchanged


def test_a_trial_is_judged_a_success_a_drop_or_a_fall():
  """A scripted box policy: hold the keyframe (zero actions). With the target pillar under the box
  where it starts and the hands clear of it, the trial succeeds at once; with no pillar under it the
  box falls to the floor: a drop."""
  cfg = task_entry("g1-box").config()
  env = Env(make_task("g1-box", cfg), EnvConfig(nworld=1, device="cpu"))
  stored = {name: dataclasses.asdict(getattr(cfg, name)) for name in task_entry("g1-box").sections()}
  player = BoxPlayer(Sidecar(sidecar(env, {"task": "g1-box", "config": stored}, "none")),
                     policy=lambda obs: np.zeros(16, np.float32))  # fmt: skip
  player.set_target(float(np.hypot(*player.hold[:2])), float(np.arctan2(player.hold[1], player.hold[0])))
  r = transport(player, 2.0)
  assert r["success"] and r["success_s"] <= 0.1 and not r["fell"] and not r["dropped"]
  player.set_target()  # the trained target behind, and the start pillar taken away from under the box
  player.reset()
  player.data.mocap_pos[player.pillars[0], 2] = -5.0
  r = transport(player, 2.0, reset=False)
  assert r["dropped"] and not r["success"] and not r["fell"]
