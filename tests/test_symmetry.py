"""The symmetry loss (Eq. 5-6): each task's M_s and M_a against the physics. A state mirrored about
the sagittal plane gives the mirrored observation (MuJoCo C's player computes both), and the
mirrored action drives it to the mirrored next state; then the loss in the PPO update."""

import dataclasses

import mujoco
import numpy as np
import pytest
import torch

from catwarp import symmetry
from catwarp.config import EnvConfig
from catwarp.env import Env
from catwarp.export import Sidecar, sidecar
from catwarp.tasks import make_task, task_entry


def _player(task_name: str, player_type=None, **sections):
  """(the task, MuJoCo C's player of it); `sections` replace sections of the task's default config."""
  from catwarp.sim2sim import MujocoPlayer

  cfg = dataclasses.replace(task_entry(task_name).config(), **sections)
  env = Env(make_task(task_name, cfg), EnvConfig(nworld=1, device="cpu"))
  stored = {name: dataclasses.asdict(getattr(cfg, name)) for name in task_entry(task_name).sections()}
  side = Sidecar(sidecar(env, {"task": task_name, "config": stored}, "none"))
  return env.task, (player_type or MujocoPlayer)(side, policy=None)


def _mirror_state(m: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray, mirror_name) -> tuple[np.ndarray, np.ndarray]:
  """A state's mirror image about the world's x-z plane: free joints' positions (x, -y, z), their
  orientations (w, -x, y, -z), linear velocities (world) (vx, -vy, vz) and angular ones (body frame)
  (-wx, wy, -wz); every hinge takes its mirror joint's angle and speed, signed (joint_mirror)."""
  q, v = qpos.copy(), qvel.copy()
  hinges = tuple(m.joint(j).name for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE)
  perm, sign = symmetry.joint_mirror(m, hinges, mirror_name)
  qa = np.array([m.jnt_qposadr[m.joint(j).id] for j in hinges])
  da = np.array([m.jnt_dofadr[m.joint(j).id] for j in hinges])
  q[qa], v[da] = sign * qpos[qa[perm]], sign * qvel[da[perm]]
  for j in range(m.njnt):
    if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
      a, b = m.jnt_qposadr[j], m.jnt_dofadr[j]
      q[a : a + 7] = qpos[a : a + 7] * [1, -1, 1, 1, -1, 1, -1]
      v[b : b + 6] = qvel[b : b + 6] * [1, -1, 1, -1, 1, -1]
  return q, v


def _random_state(player, rng, height: float = 2.0):
  """A moving robot in the air (no contact: the dynamics alone), tilted and turning."""
  d, m = player.data, player.mjm
  mujoco.mj_resetDataKeyframe(m, d, 0)
  d.qpos[:3] = [0.3, 0.2, height]
  quat = np.zeros(4)
  mujoco.mju_euler2Quat(quat, rng.normal(0, 0.3, 3), "xyz")
  d.qpos[3:7] = quat
  d.qpos[7 : m.njnt + 6] += rng.normal(0, 0.2, m.njnt - 1)  # the robot's hinges follow its free joint
  d.qvel[: m.njnt + 5] = rng.normal(0, 1.0, m.njnt + 5)
  player.phase = float(rng.uniform())
  player.last_action = rng.normal(0, 0.5, len(player.joints))
  player.command = rng.normal(0, 0.5, 3)
  mujoco.mj_forward(m, d)


@pytest.mark.parametrize("task_name", ["g1-flat", "solo12-flat", "g1-flat+lin_vel", "g1-rough+lin_vel"])
def test_a_mirrored_state_gives_the_mirrored_observation_and_the_mirrored_action_the_mirrored_motion(task_name):
  """+lin_vel: with --velocity.actor-lin-vel, whose block mirrors as a polar vector (g1-rough's
  robot is in the air, so the terrain below, which has no mirror image, plays no part)."""
  task_name, _, extra = task_name.partition("+")
  velocity = dataclasses.replace(task_entry(task_name).config().velocity, actor_lin_vel=True)
  task, player = _player(task_name, **({"velocity": velocity} if extra else {}))
  assert ("lin_vel" in task.obs_layout.slices()) == bool(extra)
  mirror = task.mirror(player.mjm)
  mirror_name = task.description.mirror_name
  rng = np.random.default_rng(0)
  for _ in range(3):
    _random_state(player, rng)
    state = (
      player.data.qpos.copy(),
      player.data.qvel.copy(),
      player.phase,
      player.last_action.copy(),
      player.command.copy(),
    )
    obs = player.observe()
    action = rng.normal(0, 1.0, len(player.joints)).astype(np.float32)
    player.policy = lambda o, a=action: a
    player.step()
    after = player.data.qpos.copy(), player.data.qvel.copy()
    after_obs = player.observe()
    # the mirror image: the feet's clocks swapped (offsets 0 and 1/2: half a cycle on), the command mirrored
    q, v = _mirror_state(player.mjm, state[0], state[1], mirror_name)
    player.data.qpos[:], player.data.qvel[:] = q, v
    mujoco.mj_forward(player.mjm, player.data)
    player.phase = (state[2] + 0.5) % 1.0
    player.last_action = state[3][mirror.act_perm] * mirror.act_sign
    player.command = state[4] * [1, -1, -1]
    np.testing.assert_allclose(player.observe(), obs[mirror.obs_perm] * mirror.obs_sign, atol=1e-6)
    mirrored_action = (action[mirror.act_perm] * mirror.act_sign).astype(np.float32)
    player.policy = lambda o, a=mirrored_action: a
    player.step()
    # the robots are mirror images to within their URDF's own asymmetry (the G1's torso centre of mass
    # sits 0.7 mm off the midline, Solo-12's upper legs' 28 um): within 1 mm and 0.01 rad/s after one
    # control period of motions 50 times larger
    want_q, want_v = _mirror_state(player.mjm, *after, mirror_name)
    assert np.abs(after[0][7:] - state[0][7:]).max() > 0.05
    np.testing.assert_allclose(player.data.qpos, want_q, atol=1e-3)
    np.testing.assert_allclose(player.data.qvel, want_v, atol=0.1)
    np.testing.assert_allclose(player.observe(), after_obs[mirror.obs_perm] * mirror.obs_sign, atol=0.1)


def test_the_box_tasks_mirror_holds_for_its_box_blocks():
  """g1-box: the box, its target and the hands mirrored with the robot give the mirrored
  observation, the two hands' vectors swapping sides."""
  from catwarp.sim2sim_box import BoxPlayer

  task, player = _player("g1-box", BoxPlayer)
  mirror = task.mirror(player.mjm)
  assert sorted(mirror.act_perm[12:].tolist()) == [12, 13, 14, 15]  # the arms swap sides too
  rng = np.random.default_rng(1)
  player.set_target(1.0, 2.5)
  player.reset()
  d = player.data
  d.qvel[:] = rng.normal(0, 0.5, player.mjm.nv)
  d.qpos[7:36] += rng.normal(0, 0.1, 29)
  mujoco.mj_forward(player.mjm, d)
  player.last_action = rng.normal(0, 0.5, 16)
  obs, target = player.observe(), player.target.copy()
  q, v = _mirror_state(player.mjm, d.qpos.copy(), d.qvel.copy(), task.description.mirror_name)
  d.qpos[:], d.qvel[:] = q, v
  mujoco.mj_forward(player.mjm, d)
  player.phase = (player.phase + 0.5) % 1.0
  player.last_action = player.last_action[mirror.act_perm] * mirror.act_sign
  player.target = target * [1, -1, 1]
  # 1e-4: the hands' sites sit on colliders fitted to each hand's own mesh, mirror images to 10 um
  np.testing.assert_allclose(player.observe(), obs[mirror.obs_perm] * mirror.obs_sign, atol=1e-4)


def test_every_legged_task_has_a_mirror_and_a_bad_one_is_refused():
  for name in ("g1-flat", "g1-rough", "solo12-flat", "g1-box"):
    task = make_task(name)
    m = task.mirror(task.build_model())
    assert len(m.obs_perm) == task.num_obs and len(m.act_perm) == task.num_actions
  with pytest.raises(ValueError, match="not its own inverse"):
    symmetry.Mirror(np.array([1, 2, 0]), np.ones(3), np.array([0]), np.ones(1))
  with pytest.raises(ValueError, match="no mirror for the observation blocks q, qdot"):
    symmetry.layout_mirror(make_task("g1-flat").obs_layout, {})


def test_the_symmetry_loss_is_eq5_and_the_update_lowers_it():
  """L_sym on a hand-made batch (mu and the mirrored mu given), then PPO updates with
  --ppo.symmetry-coef 1 bring an untrained policy's L_sym down, and with 0 the update is the plain one."""
  from catwarp.config import PPOConfig
  from catwarp.modules import ActorCritic
  from catwarp.ppo import PPO, Rollout

  obs_map, act_map = (np.array([1, 0, 2]), np.array([1.0, 1.0, -1.0])), (np.array([1, 0]), np.array([-1.0, -1.0]))
  mirror = symmetry.Mirror(*obs_map, *act_map).on("cpu")
  mu = torch.tensor([[1.0, 2.0], [0.0, 0.0]])
  mu_m = torch.tensor([[2.0, -1.0], [3.0, 4.0]])  # M_a(mu_m) = [[1, -2], [-4, -3]]
  w = torch.tensor([1.0, 1.0])
  want = (np.linalg.norm([0.0, 4.0]) + np.linalg.norm([4.0, 3.0])) / 2  # 4.5
  assert float(symmetry.symmetry_loss(mu, mu_m, mirror, w)) == pytest.approx(want, rel=1e-6)

  def rollout(seed):
    g = torch.Generator().manual_seed(seed)
    t, n = 4, 32
    r = Rollout.empty(t, n, 3, 3, 2, "cpu")
    r.obs.copy_(torch.randn(t, n, 3, generator=g))
    r.critic_obs.copy_(r.obs)
    r.actions.copy_(torch.randn(t, n, 2, generator=g))
    r.rewards.copy_(torch.rand(t, n, generator=g))
    return r

  def trained(coef):
    torch.manual_seed(0)
    pol = ActorCritic(3, 3, 2, (16,), (16,))
    cfg = PPOConfig(horizon=4, minibatch_size=64, epochs=4, symmetry_coef=coef, lr=1e-3, lr_schedule="fixed")
    ppo = PPO(pol, cfg, "cpu", mirror=mirror if coef else None)
    stats = [ppo.update(r, torch.zeros(32), 0.0) for _ in range(20)]
    with torch.no_grad():
      after = float(symmetry.symmetry_loss(pol.mu(r.obs[0]), pol.mu(mirror.obs(r.obs[0])), mirror, torch.ones(32)))
    return pol, stats, after

  r = rollout(0)
  _, stats, symmetric = trained(1.0)
  plain, stats0, asymmetric = trained(0.0)
  assert symmetric < 0.1 * asymmetric and stats[-1]["symmetry"] < 0.1 * stats[0]["symmetry"]  # 0.013 vs 1.59 here
  assert all(s["symmetry"] == 0.0 for s in stats0)
  torch.manual_seed(0)
  ref = ActorCritic(3, 3, 2, (16,), (16,))
  ref_ppo = PPO(ref, PPOConfig(horizon=4, minibatch_size=64, epochs=4, lr=1e-3, lr_schedule="fixed"), "cpu")
  for _ in range(20):
    ref_ppo.update(r, torch.zeros(32), 0.0)
  for a, b in zip(plain.parameters(), ref.parameters()):
    assert torch.equal(a, b)  # coef 0: the plain update, to the bit
  with pytest.raises(ValueError, match="--ppo.symmetry-coef needs the task's mirror"):
    PPO(ActorCritic(3, 3, 2, (16,), (16,)), PPOConfig(symmetry_coef=0.5), "cpu")
