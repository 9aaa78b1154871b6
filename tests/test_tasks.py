"""Every registered task, built on the CPU: its sizes, and its layout against what its kernels write.

A constraint written at a wrong offset, or an observation block out of place, fails here: the
checks read each term's slice of c (and of obs) by the layout's name and compare it with the same
quantity computed in numpy from the MuJoCo state.
"""

import mujoco
import numpy as np
import pytest
import torch

from catwarp.config import EnvConfig
from catwarp.env import Env
from catwarp.tasks import TASKS, make_task
from catwarp.tasks.velocity import VelocityTask


def _env(name: str, nworld: int = 3) -> Env:
  return Env(make_task(name), EnvConfig(nworld=nworld, device="cpu", seed=2, stagger_episodes=False))


def _quat_mat(q: np.ndarray) -> np.ndarray:
  m = np.zeros(9)
  mujoco.mju_quat2Mat(m, q.astype(np.float64))
  return m.reshape(3, 3)


@pytest.mark.parametrize("name", list(TASKS))
def test_a_task_builds_steps_and_writes_its_whole_layout(name):
  env = _env(name)
  t = env.task
  assert env.view("obs").shape == (3, t.num_obs) and env.view("c").shape == (3, t.layout.size)
  assert env.view("critic_obs").shape == (3, t.num_critic_obs)
  env.reset()
  rng = np.random.default_rng(0)
  for _ in range(5):
    env.step(torch.as_tensor(rng.uniform(-1, 1, (3, t.num_actions)), dtype=torch.float32))
  assert torch.isfinite(env.view("c")).all() and torch.isfinite(env.view("obs")).all()
  assert env.view("metrics").shape[1] >= len(t.metrics)


def _velocity_tasks():
  return [n for n in TASKS if isinstance(make_task(n), VelocityTask)]


@pytest.mark.parametrize("name", _velocity_tasks())
def test_velocity_task_constraints_sit_where_its_layout_says(name):
  env = _env(name)
  t: VelocityTask = env.task
  env.reset()
  rng = np.random.default_rng(1)
  actions = torch.as_tensor(rng.uniform(-2, 2, (3, t.num_actions)), dtype=torch.float32)
  env.step(actions)  # the terminal values: c is written before any reset of this step
  c, d, m = env.view("c").numpy(), env.d, env.mjm
  s = t.layout.slices()
  qpos, qvel = d.qpos.numpy(), d.qvel.numpy()
  force = d.actuator_force.numpy()
  limits = t.description.joint_limits()
  qadr = [m.jnt_qposadr[m.joint(j).id] for j in t.joints]
  dadr = [m.jnt_dofadr[m.joint(j).id] for j in t.joints]
  act = t.actuator_ids(m)
  tau_lim = np.array([t.cfg.torque_fraction * limits[j].effort for j in t.joints])
  qd_lim = np.array([t.cfg.joint_velocity_fraction * limits[j].velocity for j in t.joints])
  done = env.view("done").numpy()
  assert not done.all()
  for w in range(3):
    if done[w]:
      continue  # reset worlds hold the new episode's state, not the one c was computed on
    q = qpos[w, qadr]
    np.testing.assert_allclose(c[w, s["joint_upper"]], q - [limits[j].upper for j in t.joints], atol=1e-5)
    np.testing.assert_allclose(c[w, s["joint_lower"]], [limits[j].lower for j in t.joints] - q, atol=1e-5)
    np.testing.assert_allclose(c[w, s["torque"]], np.abs(force[w, act]) - tau_lim, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(c[w, s["joint_velocity"]], np.abs(qvel[w, dadr]) - qd_lim, rtol=1e-5, atol=1e-4)
    g = _quat_mat(qpos[w, 3:7]).T @ [0, 0, -1]
    assert c[w, s["ori"]][0] == pytest.approx(np.linalg.norm(g[:2]) - t.cfg.ori_lim, abs=1e-5)
    assert c[w, s["height"]][0] == pytest.approx(t.cfg.h_min - qpos[w, 2], abs=1e-5)
    assert set(np.unique(c[w, s["gait"]])) <= {0.0, 1.0}
  assert s["gait"].stop - s["gait"].start == t.description.nfeet


@pytest.mark.parametrize("name", _velocity_tasks())
def test_velocity_task_observation_blocks_sit_where_its_layout_says(name):
  env = _env(name)
  t: VelocityTask = env.task
  env.reset()
  env.step(torch.zeros(3, t.num_actions))
  # the actor's inputs as the kernels write them: a task that adds noise to the actor's copy keeps
  # them noise-free in the critic's first columns (tests/test_rough.py checks the noise)
  noisy = getattr(t, "separate_critic_obs", False)
  obs = env.view("critic_obs").numpy()[:, : t.num_obs] if noisy else env.view("obs").numpy()
  d, m = env.d, env.mjm
  lay = t.obs_layout
  qpos, qvel = d.qpos.numpy(), d.qvel.numpy()
  qadr = [m.jnt_qposadr[m.joint(j).id] for j in t.joints]
  q0 = m.key_qpos[0][qadr]
  offsets = np.array(t.description.gait_phase_offsets)
  phase, command = t.phase.numpy(), t.command.numpy()
  for w in range(3):
    np.testing.assert_allclose(obs[w, lay["q"]], qpos[w, qadr] - q0, atol=1e-5)
    np.testing.assert_allclose(obs[w, lay["ang_vel"]], qvel[w, 3:6], atol=1e-5)
    phi = 2 * np.pi * (phase[w] + offsets)
    np.testing.assert_allclose(obs[w, lay["phase"]], np.stack([np.cos(phi), np.sin(phi)], 1).ravel(), atol=1e-4)
    np.testing.assert_allclose(obs[w, lay["command"]], command[w], atol=1e-6)


def test_cartpole_constraint_is_the_rail_limit():
  env = _env("cartpole")
  env.reset()
  env.step(torch.ones(3, 1))
  x = env.d.qpos.numpy()[:, 0]
  np.testing.assert_allclose(
    env.view("c").numpy()[:, env.task.layout.slices()["cart_position"]][:, 0], np.abs(x) - env.task.cfg.x_lim, atol=1e-6
  )


def test_a_task_may_give_its_critic_other_observations(tmp_path):
  """An asymmetric critic is declared by the task (num_critic_obs != num_obs) and written by its
  observe into io.critic_obs; the runner's critic then reads those."""
  import warp as wp

  from catwarp.config import PPOConfig, RunConfig
  from catwarp.runner import Runner
  from catwarp.tasks.cartpole import CartPoleTask

  @wp.kernel
  def privileged_kernel(
    obs: wp.array2d(dtype=float), qpos: wp.array2d(dtype=float), critic_obs: wp.array2d(dtype=float)
  ):
    w = wp.tid()
    for k in range(5):
      critic_obs[w, k] = obs[w, k]
    critic_obs[w, 5] = qpos[w, 1]  # the pole angle itself: only the critic gets it

  class PrivilegedCartPole(CartPoleTask):
    num_critic_obs = 6

    def observe(self, io, only_reset):
      super().observe(io, only_reset)
      wp.launch(privileged_kernel, io.nworld, inputs=[io.obs, io.d.qpos, io.critic_obs])

  env = Env(PrivilegedCartPole(), EnvConfig(nworld=8, device="cpu", seed=0))
  assert env.view("critic_obs").data_ptr() != env.view("obs").data_ptr()
  env.reset()
  env.step(torch.zeros(8, 1))
  np.testing.assert_allclose(env.view("critic_obs")[:, 5].numpy(), env.d.qpos.numpy()[:, 1], atol=1e-6)
  np.testing.assert_allclose(env.view("critic_obs")[:, :5].numpy(), env.view("obs").numpy(), atol=1e-6)
  ppo = PPOConfig(horizon=4, minibatch_size=16, epochs=1, actor_hidden=(8,), critic_hidden=(8,))
  runner = Runner(env, ppo, RunConfig(console=False, log_dir=str(tmp_path), max_iterations=1))
  assert runner.policy.critic[0].in_features == 6 and runner.policy.actor[0].in_features == 5
  runner.learn()
  assert runner.iteration == 1


def test_the_package_exports_its_main_names():
  import catwarp

  for name in catwarp.__all__:
    assert getattr(catwarp, name) is not None, name
  assert catwarp.TASKS is TASKS
