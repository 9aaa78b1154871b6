"""g1-box on the CPU: the scene a reset makes, the scripted drop at the target, a few training
iterations."""

import mujoco_warp as mjw
import numpy as np
import pytest
import torch
import warp as wp

from catwarp.cli import main
from catwarp.config import EnvConfig
from catwarp.env import Env
from catwarp.tasks import make_task
from catwarp.tasks.g1_box import G1_ARMS


@pytest.fixture(scope="module")
def env():
  return Env(make_task("g1-box"), EnvConfig(nworld=6, device="cpu", seed=4, stagger_episodes=False))


def _yaw(q):
  return np.arctan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))


def test_a_reset_puts_the_box_between_the_hands_and_the_target_behind(env):
  env.reset()
  t, c = env.task, env.task.box_cfg
  qpos = wp.to_torch(env.d.qpos).numpy()
  mocap = env.d.mocap_pos.numpy()
  box, target, hands = t.box_pos.numpy(), t.target_pos.numpy(), t.hand_pos.numpy()
  start, goal = t.scene.start_pillar, t.scene.target_pillar
  for w in range(env.nworld):
    base, yaw = qpos[w, :3], _yaw(qpos[w, 3:7])
    # on the start pillar, its bottom on the pillar's top, between the hands (the first observation's)
    np.testing.assert_allclose(mocap[w, start, :2], box[w, :2], atol=1e-5)
    assert box[w, 2] == pytest.approx(c.pillar_height + c.size / 2, abs=1e-5)
    assert np.linalg.norm(hands[w].mean(0)[:2] - box[w, :2]) < 0.03
    inner = np.linalg.norm(hands[w, 0] - hands[w, 1]) / 2
    assert c.size / 2 < inner < c.size / 2 + 0.06  # each hand beside the box, not inside it
    # the target: on the half circle behind the robot, its centre where the box's would rest there
    off = target[w, :2] - base[:2]
    assert np.linalg.norm(off) == pytest.approx(c.target_radius, abs=1e-4)
    bearing = np.angle(np.exp(1j * (np.arctan2(off[1], off[0]) - yaw)))
    assert abs(bearing) >= np.pi / 2 - 1e-4
    np.testing.assert_allclose(mocap[w, goal, :2], target[w, :2], atol=1e-5)
    assert target[w, 2] == pytest.approx(c.pillar_height + c.size / 2, abs=1e-5)
  assert np.ptp(target[:, :2] - qpos[:, :2], axis=0).max() > 0.1  # a pillar of its own per world


def test_the_box_let_go_on_the_target_pillar_earns_the_drop_reward_without_violation(env):
  """A scripted scene: the box set on the target pillar by hand, the arms spread (q_B->T) and away
  from it. 1_B->T is on, the drop reward is at its maximum, c_B->T holds, the hands' terms are 0."""
  env.reset()
  t, io = env.task, env.io
  with env.scoped():
    qpos = wp.to_torch(env.d.qpos)
    target = torch.as_tensor(t.target_pos.numpy())
    drop = dict(G1_ARMS.drop_pose)
    for j, adr in zip(G1_ARMS.joints, t.arm_qadr.numpy()):
      qpos[:, int(adr)] = drop[j]
    a = t.scene.box_qadr
    qpos[:, a : a + 3] = target
    qpos[:, a + 3 : a + 7] = torch.tensor([1.0, 0.0, 0.0, 0.0])
    mjw.forward(env.m, env.d)  # sites, contacts and sensors of this state
    t.evaluate(io)
  m = env.view("metrics").numpy()
  cols = t.metrics_layout()
  assert np.all(m[:, cols["box_at_target"]] == 1.0)
  np.testing.assert_allclose(m[:, cols["r_drop"]].ravel(), 2.0, atol=1e-3)  # no force, the arms at q_B->T
  assert np.all(m[:, cols["r_left"]] == 0) and np.all(m[:, cols["r_right"]] == 0)  # the hands are away
  c = env.view("c").numpy()[:, t.layout["box_drop"]]
  assert np.all(c <= 0)  # letting go at the target violates nothing


def test_g1_box_trains_a_few_iterations_on_the_cpu(tmp_path):
  args = ["train", "g1-box", "--env.nworld", "4", "--env.device", "cpu", "--ppo.horizon", "4", "--ppo.minibatch-size", "8",
          "--ppo.epochs", "1", "--ppo.actor-hidden", "32", "--ppo.critic-hidden", "32", "--run.max-iterations", "3",
          "--run.no-console", "--run.log-dir", str(tmp_path), "--run.run-name", "box"]  # fmt: skip
  assert main(args) == 0
  payload = torch.load(tmp_path / "box" / "model.pt", weights_only=False)
  assert payload["task"] == "g1-box" and payload["num_actions"] == 16 and len(payload["history"]) == 3
  row = payload["history"][-1]
  assert {"box_at_target", "r_carry", "r_drop", "violation/box_drop"} <= set(row)
  assert np.isfinite([row["reward"], row["r_carry"]]).all()
