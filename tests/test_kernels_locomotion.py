"""Observation, reward, constraint and foot kernels against numpy on hand-made states.

Worlds have a free base and two hinge joints: nq = 9, nv = 8, actuators 0 and 1 drive the hinges.
"""

import numpy as np
import pytest
import warp as wp

from catwarp.kernels import constraints as cstr_k
from catwarp.kernels import feet as feet_k
from catwarp.kernels import locomotion as loco_k
from catwarp.kernels.ground import flat_ground
from catwarp.kernels.layout import layout_of, make_struct
from catwarp.tasks.velocity import VelocityTask
from tests.helpers import f32, feet, i32, joints, launch, reversed_layout
from tests.helpers import gait as gait_clocks

N, J = 3, 2


def quat_to_mat(q):
  w, x, y, z = q
  return np.array([
    [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
    [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
    [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
  ])  # fmt: skip


@pytest.fixture
def state():
  rng = np.random.default_rng(1)
  qpos = np.zeros((N, 9), np.float32)
  qvel = rng.normal(size=(N, 8)).astype(np.float32)
  for w in range(N):
    q = rng.normal(size=4)
    qpos[w, 3:7] = q / np.linalg.norm(q)
  qpos[:, 2] = [0.75, 0.5, 0.3]
  qpos[:, 7:] = rng.uniform(-1, 1, size=(N, 2))
  return qpos, qvel


def np_base(qpos, qvel):
  out = []
  for w in range(N):
    r = quat_to_mat(qpos[w, 3:7])
    out.append((r.T @ [0, 0, -1], r.T @ qvel[w, :3]))
  return out


@pytest.mark.parametrize("reorder", [False, True], ids=["layout", "reversed layout"])
@pytest.mark.parametrize("offsets", [(0.0, 0.5), (0.0, 0.5, 0.5, 0.0)], ids=["biped", "trot"])
def test_observation_layout(state, offsets, reorder):
  qpos, qvel = state
  q0 = np.array([0.1, -0.2], np.float32)
  last = np.array([[0.5, -0.5]] * N, np.float32)
  phase = np.array([0.0, 0.25, 0.6], np.float32)
  cmd = np.arange(N * 3, dtype=np.float32).reshape(N, 3)
  nf = len(offsets)
  lay = loco_k.obs_layout(J, nf) + layout_of(("command", 3))  # a velocity task's: proprioception, then its command
  if reorder:
    lay = reversed_layout(lay)
  nobs = 3 * J + 2 * nf + 9
  obs = wp.zeros((N, nobs), dtype=float, device="cpu")
  head = [joints(q0), gait_clocks(offsets)]
  data = [f32(qpos), f32(qvel), f32(last), f32(phase)]
  o_obs = lay.offsets(loco_k.ObsOffsets, partial=True)
  o_cmd = lay.offsets(loco_k.CommandOffsets, partial=True)

  def observe(only_reset, done, out):
    launch(loco_k.observation_kernel, N, [*head, only_reset, *data, done, o_obs, out])
    launch(loco_k.command_observation_kernel, N, [only_reset, f32(cmd), done, o_cmd, out])

  observe(0, i32([0] * N), obs)
  o = obs.numpy()
  for w, (g, _) in enumerate(np_base(qpos, qvel)):
    np.testing.assert_allclose(o[w, lay["q"]], qpos[w, 7:] - q0, atol=1e-6)
    np.testing.assert_allclose(o[w, lay["qdot"]], qvel[w, 6:], atol=1e-6)
    np.testing.assert_allclose(o[w, lay["last_action"]], last[w])
    np.testing.assert_allclose(o[w, lay["ang_vel"]], qvel[w, 3:6], atol=1e-6)
    np.testing.assert_allclose(o[w, lay["gravity"]], g, atol=1e-5)
    phi = 2 * np.pi * (phase[w] + np.array(offsets))  # foot f's clock
    np.testing.assert_allclose(o[w, lay["phase"]], np.stack([np.cos(phi), np.sin(phi)], 1).ravel(), atol=1e-5)
    np.testing.assert_allclose(o[w, lay["command"]], cmd[w])
  assert lay.size == nobs and (reorder or lay["command"].stop == nobs)
  if nf == 2:  # the biped's: the right leg's clock is the left's plus pi
    phi = 2 * np.pi * phase[1]
    np.testing.assert_allclose(
      o[1, lay["phase"]], [np.cos(phi), np.sin(phi), np.cos(phi + np.pi), np.sin(phi + np.pi)], atol=1e-5
    )
  # only_reset leaves worlds that were not reset untouched
  obs2 = wp.zeros((N, nobs), dtype=float, device="cpu")
  observe(1, i32([0, 1, 0]), obs2)
  assert np.all(obs2.numpy()[[0, 2]] == 0) and np.allclose(obs2.numpy()[1], o[1])


def test_rewards_table1(state):
  qpos, qvel = state
  tau = np.array([[10.0, -20.0, 99.0], [0.0, 0.0, 1.0], [3.0, 4.0, 0.0]], np.float32)  # actuator 2 not a policy joint
  cmd = np.array([[0.6, 0.0, 0.0], [0.0, 0.3, -0.5], [1.0, 1.0, 1.0]], np.float32)
  outs = [wp.zeros(N, dtype=float, device="cpu") for _ in range(3)]
  metrics = wp.zeros((N, 2), dtype=float, device="cpu")  # the task's metrics: tracking term, error
  w_tau = -0.01
  columns = make_struct(loco_k.TrackingMetrics, track_lin=0, track_err=1)
  launch(
    loco_k.reward_kernel, N, [joints(), 1.0, w_tau, f32(qpos), f32(qvel), f32(tau), f32(cmd), *outs, columns, metrics]
  )
  r_vel, r_tau, reward = (o.numpy() for o in outs)
  track, track_err = metrics.numpy()[:, 0], metrics.numpy()[:, 1]
  assert [m.name for m in VelocityTask.metrics] == ["track_lin", "track_err"]  # the columns the kernel writes
  for w, (_, v) in enumerate(np_base(qpos, qvel)):
    err = np.linalg.norm(cmd[w, :2] - v[:2])
    lin = np.exp(-err / 0.25)
    ang = 0.5 * np.exp(-abs(cmd[w, 2] - qvel[w, 5]) / 0.25)
    assert track[w] == pytest.approx(lin, rel=1e-4, abs=1e-7)
    assert r_vel[w] == pytest.approx(lin + ang, rel=1e-4)
    assert r_tau[w] == pytest.approx(np.linalg.norm(tau[w, :2]), rel=1e-5)
    assert reward[w] == pytest.approx(lin + ang + w_tau * np.linalg.norm(tau[w, :2]), rel=1e-4)
    assert track_err[w] == pytest.approx(err, rel=1e-4)
  # the torque term alone, added to a reward another kernel wrote (the box task's)
  base = f32([1.0, 2.0, 3.0])
  r_tau_only = wp.zeros(N, dtype=float, device="cpu")
  launch(loco_k.torque_reward_kernel, N, [joints(), w_tau, f32(tau), r_tau_only, base])
  np.testing.assert_allclose(r_tau_only.numpy(), r_tau, rtol=1e-6)
  np.testing.assert_allclose(base.numpy(), [1.0, 2.0, 3.0] + w_tau * np.linalg.norm(tau[:, :2], axis=1), rtol=1e-6)


@pytest.mark.parametrize(
  "offsets, ground_z, reorder",
  [((0.0, 0.5), 0.0, False), ((0.0, 0.5, 0.5, 0.0), 0.0, False), ((0.0, 0.5), 0.3, False), ((0.0, 0.5), 0.0, True)],
  ids=["biped", "trot", "raised ground", "reversed layout"],
)
def test_constraints_table1(state, offsets, ground_z, reorder):
  qpos, qvel = state
  tau = np.array([[50.0, -10.0], [0.0, 0.0], [-80.0, 5.0]], np.float32)
  act = np.array([[1.0, -1.0], [0.0, 0.0], [9.0, 0.2]], np.float32)  # 9 is clipped to 5
  last = np.array([[0.0, 0.0], [0.0, 0.5], [0.0, 0.0]], np.float32)
  phase = np.array([0.25, 0.75, 0.0], np.float32)  # sin(phi_L) = 1, -1, 0
  nf = len(offsets)
  contact = np.resize(np.array([[1, 0], [1, 1], [0, 0]], np.int32), (N, nf))
  touchdown = np.resize(np.array([[1, 0], [0, 1], [0, 0]], np.int32), (N, nf))
  last_apex = np.resize(np.array([[0.05, 0.3], [0.1, 0.2], [0.0, 0.0]], np.float32), (N, nf))
  foot_tilt = np.resize(np.array([[0.5, 0.01], [0.2, 0.2], [0.1, 0.0]], np.float32), (N, nf))
  lo, hi, tau_lim, qd_lim = [-0.5, -0.5], [0.5, 0.5], [40.0, 40.0], [1.0, 2.0]
  ar_lim, clip, dt, ori_lim, h_min, tilt_lim, h_apex = 80.0, 5.0, 0.02, 0.07, 0.6, 0.07, 0.15
  layout = cstr_k.locomotion_layout(J, nf)
  if reorder:
    layout = reversed_layout(layout)
  c = wp.zeros((N, layout.size), dtype=float, device="cpu")
  lim = make_struct(
    cstr_k.ConstraintLimits, action_rate=ar_lim, action_clip=clip, dt=dt, ori=ori_lim, h_min=h_min, tilt=tilt_lim,
    h_apex_min=f32([h_apex]),
  )  # fmt: skip
  foot = feet(N, nf, contact=contact, touchdown=touchdown, last_apex=last_apex, tilt=foot_tilt)
  launch(
    cstr_k.locomotion_constraint_kernel,
    N,
    [
      joints(lo=lo, hi=hi, tau_lim=tau_lim, qd_lim=qd_lim), gait_clocks(offsets), lim, flat_ground(ground_z), f32(qpos),
      f32(qvel), f32(tau), f32(act), f32(last), f32(phase), foot, layout.offsets(cstr_k.ConstraintOffsets), c,
    ],
  )  # fmt: skip
  c = c.numpy()
  s = layout.slices()
  for w, (g, _) in enumerate(np_base(qpos, qvel)):
    q, qd = qpos[w, 7:], qvel[w, 6:]
    np.testing.assert_allclose(c[w, s["joint_upper"]], q - hi, atol=1e-6)
    np.testing.assert_allclose(c[w, s["joint_lower"]], np.array(lo) - q, atol=1e-6)
    np.testing.assert_allclose(c[w, s["torque"]], np.abs(tau[w]) - tau_lim, atol=1e-5)
    np.testing.assert_allclose(c[w, s["joint_velocity"]], np.abs(qd) - qd_lim, atol=1e-5)
    np.testing.assert_allclose(
      c[w, s["action_rate"]], np.abs((np.clip(act[w], -clip, clip) - last[w]) / dt) - ar_lim, rtol=1e-5
    )
    assert c[w, s["ori"]][0] == pytest.approx(np.linalg.norm(g[:2]) - ori_lim, abs=1e-5)
    assert c[w, s["height"]][0] == pytest.approx(h_min - (qpos[w, 2] - ground_z), abs=1e-6)
    sins = np.sin(2 * np.pi * (phase[w] + np.array(offsets)))
    gait = (contact[w] & (sins > 0.1)) | ((1 - contact[w]) & (sins < -0.1))
    np.testing.assert_array_equal(c[w, s["gait"]], gait.astype(np.float32))
    np.testing.assert_allclose(c[w, s["clearance"]], np.where(touchdown[w], h_apex - last_apex[w], 0), atol=1e-6)
    np.testing.assert_allclose(c[w, s["tilt"]], np.where(contact[w] == 0, foot_tilt[w] - tilt_lim, 0), atol=1e-6)
  # hand check of world 0: left foot in contact during its swing phase violates c_gait
  assert c[0, s["gait"]][0] == 1.0 and c[0, s["clearance"]][0] == pytest.approx(0.1)


def test_foot_contact_and_swing_apex():
  # geoms: 0 the ground, 1 left foot, 2 right foot, 3 a shin. Contacts: world 0 left foot on the
  # ground (dist -0.001); world 1 right foot 1 cm above it (no contact); world 2 a shin on the ground;
  # world 3 the feet against each other and the right foot against the shin (neither is ground
  # contact); a pool entry past nacon that must be ignored.
  geom_foot = i32([-1, 0, 1, -1])
  geom_ground = i32([1, 0, 0, 0])
  pairs = [[0, 1], [2, 0], [3, 0], [1, 2], [2, 3], [0, 2]]
  contact_geom = wp.array(np.array(pairs, np.int32), dtype=wp.vec2i, device="cpu")
  dist = f32([-0.001, 0.01, -0.01, -0.01, -0.01, -0.01])
  worldid = i32([0, 1, 2, 3, 3, 0])
  foot_contact = wp.zeros((4, 2), dtype=int, device="cpu")
  args = [geom_foot, geom_ground, i32([5]), contact_geom, dist, worldid, foot_contact]
  launch(feet_k.foot_contact_kernel, 6, args)
  np.testing.assert_array_equal(foot_contact.numpy(), [[1, 0], [0, 0], [0, 0], [0, 0]])

  # one world, one foot (body 1) over three steps: swing up to 0.2 m, down to 0.1 m, then touchdown.
  foot_body = i32([1])
  foot = feet(1, 1, contact_prev=[[1]])
  rot = np.eye(3, dtype=np.float32)
  rot[1:, 1:] = [[np.cos(0.3), -np.sin(0.3)], [np.sin(0.3), np.cos(0.3)]]  # foot rolled by 0.3 rad
  xmat = wp.array(np.stack([np.eye(3), rot])[None].astype(np.float32), dtype=wp.mat33, device="cpu")
  ground = flat_ground(0.05)  # heights are measured from the ground, here 5 cm up
  for z, contact, want_td in [(0.2, 0, 0), (0.1, 0, 0), (0.04, 1, 1), (0.04, 1, 0)]:
    xpos = wp.array(np.array([[[0, 0, 0], [0, 0, z + 0.05]]], np.float32), dtype=wp.vec3, device="cpu")
    foot.contact.fill_(contact)
    launch(feet_k.foot_state_kernel, (1, 1), [foot_body, 0.02, ground, xpos, xmat, foot])
    assert foot.touchdown.numpy()[0, 0] == want_td
    assert foot.height.numpy()[0, 0] == pytest.approx(z, abs=1e-6)
  assert foot.last_apex.numpy()[0, 0] == pytest.approx(0.2)  # apex of the completed swing, above the ground
  assert foot.swing_time.numpy()[0, 0] == 0.0
  assert foot.tilt.numpy()[0, 0] == pytest.approx(np.sin(0.3), rel=1e-5)


def _foot_steps(foot, steps):
  """Runs foot_state_kernel for one foot over [(height, contact)]; returns the touchdown flags."""
  xmat = wp.array(np.eye(3, dtype=np.float32)[None, None], dtype=wp.mat33, device="cpu")
  out = []
  for z, contact in steps:
    xpos = wp.array(np.array([[[0, 0, z]]], np.float32), dtype=wp.vec3, device="cpu")
    foot.contact.fill_(contact)
    launch(feet_k.foot_state_kernel, (1, 1), [i32([0]), 0.02, flat_ground(), xpos, xmat, foot])
    out.append(int(foot.touchdown.numpy()[0, 0]))
  return out


def test_a_foot_spawned_in_the_air_lands_without_a_touchdown():
  # reset_kernel's state: prev = SPAWNED. A foot 4 cm up at spawn that lands at step 2 closed no swing
  # (before the fix the reset claimed contact, so its landing was a touchdown with apex 0.04 m: a
  # clearance violation for a third of fresh worlds); its next lift-off starts a real swing.
  foot = feet(1, 1, contact_prev=[[feet_k.SPAWNED]])
  td = _foot_steps(foot, [(0.04, 0), (0.03, 1), (0.03, 1), (0.12, 0), (0.03, 1)])
  assert td == [0, 0, 0, 0, 1]
  assert foot.last_apex.numpy()[0, 0] == pytest.approx(0.12)
  # a foot spawned on the ground: its first contact is no touchdown either
  foot.contact_prev.fill_(feet_k.SPAWNED)
  assert _foot_steps(foot, [(0.03, 1), (0.1, 0), (0.03, 1)]) == [0, 0, 1]
