"""Box transport kernels (Table III, Fig. 5) against numpy on hand-made worlds."""

import numpy as np
import pytest
import warp as wp

from catwarp.kernels import box as box_k
from catwarp.kernels.layout import layout_of, make_struct
from tests.helpers import f32, i32, launch

PARAMS = dict(near=0.225, at_target=0.08, carry_offset=1.5, force_scale=100.0, pose_scale=0.01, heading_scale=0.5,
              drop_force_lim=1.0, trained=1.2, keep_near=0.45, keep_far=0.3, explore_at_target=0, grace_steps=0,
              stand_scale=0.2)  # fmt: skip
WEIGHTS = dict(hands=1.0, carry=1.0, drop=2.0, heading=0.5, explore=0.25, stand=0.0)


def _quat_yaw(yaw):
  return [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]


def _worlds():
  """Four worlds: carrying (hands on the box), the box at the target with the arms spread and the
  hands pushing, one hand away and the robot walking backwards, the box at the target and let go."""
  yaw = np.array([0.3, -2.0, 1.0, 0.0])
  base = np.array([[0.0, 0.0, 0.75], [1.0, 1.0, 0.75], [-0.5, 0.2, 0.75], [2.0, 0.0, 0.75]])
  box = base + [[0.3, 0.0, 0.2], [0.2, 0.1, 0.1], [0.25, -0.1, 0.2], [0.5, 0.0, -0.1]]
  target = np.stack(
    [box[0] + [0.0, 1.0, 0.0], box[1] + [0.03, 0.02, 0.0], box[2] + [-1.0, 0.5, 0.0], box[3] + [0.0, 0.05, 0.0]]
  )
  hands = np.stack([box - [0.0, 0.12, 0.0], box + [0.0, 0.12, 0.0]], 1)  # (N, 2, 3): left, right
  hands[2, 1] = box[2] + [0.0, 0.5, 0.0]  # the right hand 50 cm away
  hands[3] = box[3] + [[0.0, 0.4, 0.0], [0.0, -0.4, 0.0]]  # let go
  force = np.array([[30.0, 25.0], [10.0, 12.0], [20.0, 0.0], [0.0, 0.0]])
  qpos = np.zeros((4, 9), np.float32)
  qpos[:, :3] = base
  qpos[:, 3:7] = [_quat_yaw(y) for y in yaw]
  qpos[:, 7:] = [[0.1, 0.9], [0.5, 0.6], [0.0, 0.0], [0.5, 0.6]]  # two arm joints; q_B->T = (0.5, 0.6)
  qvel = np.zeros((4, 8), np.float32)
  qvel[:, :2] = [[0.3, 0.0], [0.0, 0.0], [-0.4, 0.1], [0.2, 0.2]]
  return yaw, qpos, qvel, hands, box, target, force


def _vec3(x):
  return wp.array(np.asarray(x, np.float32), dtype=wp.vec3, device="cpu")


def _rewards(params: dict, weights: dict = WEIGHTS) -> tuple[np.ndarray, np.ndarray]:
  """(terms (4, 8), reward (4,)) of box_reward_kernel on _worlds() with `params` and `weights`:
  world 2 a 3 m transport, q_B->T = (0.5, 0.6)."""
  yaw, qpos, qvel, hands, box, target, force = _worlds()
  d0 = np.linalg.norm(target - box, axis=1)
  d0[2] = 3.0
  terms = wp.zeros((4, 8), dtype=float, device="cpu")
  reward = wp.zeros(4, dtype=float, device="cpu")
  cols = make_struct(
    box_k.BoxTerms, r_left=0, r_right=1, r_carry=2, r_drop=3, r_heading=4, r_explore=5, box_at_target=6, r_stand=7
  )
  launch(
    box_k.box_reward_kernel,
    4,
    [
      make_struct(box_k.BoxParams, **params), make_struct(box_k.BoxRewardWeights, **weights), i32([7, 8]),
      f32([0.5, 0.6]), f32(qpos), f32(qvel), _vec3(hands), _vec3(box), _vec3(target), f32(d0), f32(force), reward,
      cols, terms,
    ],
  )  # fmt: skip
  return terms.numpy(), reward.numpy()


@pytest.mark.parametrize("code, value", [(1, 0.0), (2, 1.0)])
def test_exploration_at_the_target_changes_only_the_delivered_worlds(code, value):
  """--box.explore-at-target off (code 1) and max (2): r_explore is 0, or 1, where the box is at the
  target (worlds 1 and 3; the third walks, so Table III's term was neither), every other term and
  world as Table III's."""
  on, reward_on = _rewards(PARAMS)
  got, reward = _rewards({**PARAMS, "explore_at_target": code})
  assert 0.0 < on[3, 5] < 1.0 and got[3, 5] == value and got[1, 5] == value
  np.testing.assert_array_equal(got[[0, 2]], on[[0, 2]])
  np.testing.assert_array_equal(np.delete(got, 5, axis=1), np.delete(on, 5, axis=1))
  for w in (1, 3):
    assert reward[w] == pytest.approx(reward_on[w] + WEIGHTS["explore"] * (value - on[w, 5]), abs=1e-6)


def test_table_iii_rewards_match_numpy():
  yaw, qpos, qvel, hands, box, target, force = _worlds()
  # world 2's transport started 3 m away (a long one, Fig. 5): r_T reads its distance as seen
  d0 = np.linalg.norm(target - box, axis=1)
  d0[2] = 3.0
  q_drop = np.array([0.5, 0.6])
  got, reward = _rewards(PARAMS)
  p = PARAMS
  for w in range(4):
    bt = target[w] - box[w]
    at = float(np.linalg.norm(bt) < p["at_target"])
    ind = -1.0 if at else 1.0
    r_hand = [ind * (p["near"] - d) if d <= p["near"] else 0.0 for d in np.linalg.norm(box[w] - hands[w], axis=1)]
    r_carry = p["carry_offset"] - _scaled(np.linalg.norm(bt), d0[w], p["trained"], p["keep_near"], p["keep_far"])
    r_drop = at * (
      np.exp(-force[w].sum() / p["force_scale"]) + np.exp(-np.linalg.norm(qpos[w, 7:] - q_drop) / p["pose_scale"])
    )
    to_target = target[w] - qpos[w, :3]
    psi = np.angle(np.exp(1j * (np.arctan2(to_target[1], to_target[0]) - yaw[w])))
    r_heading = np.exp(-(psi**2) / p["heading_scale"])
    v = qvel[w, :2]
    moving = np.linalg.norm(v) > 1e-6
    r_explore = v @ bt[:2] / (np.linalg.norm(v) * np.linalg.norm(bt[:2])) if moving else 0.0  # standing: 0
    r_stand = at * np.exp(-(v @ v) / p["stand_scale"] ** 2)
    want = [*r_hand, r_carry, r_drop, r_heading, r_explore, at, r_stand]
    np.testing.assert_allclose(got[w], want, rtol=1e-4, atol=1e-5, err_msg=f"world {w}")
    total = (WEIGHTS["hands"] * sum(r_hand) + WEIGHTS["carry"] * r_carry + WEIGHTS["drop"] * r_drop
             + WEIGHTS["heading"] * r_heading + WEIGHTS["explore"] * r_explore)  # fmt: skip
    assert reward[w] == pytest.approx(total, rel=1e-4, abs=1e-5)
  # the indicators as the paper defines them: +1 carrying, 0 beyond near, -1 at the target
  assert got[0, 0] > 0 and got[0, 1] > 0  # carrying: both hands rewarded for being close
  assert got[1, 0] < 0 and got[1, 1] < 0 and got[1, 6] == 1  # at the target: pushed away
  assert got[2, 1] == 0  # the far hand counts nothing
  assert got[3, 3] == pytest.approx(2.0, abs=1e-6)  # let go, arms spread: both drop terms at 1
  assert got[2, 5] > 0.9 and got[0, 5] == pytest.approx(0.0, abs=1e-6)  # towards the target / across its way
  # the long transport's 1.12 m is seen as 0.45 + 0.67 x 0.45 / 2.25 = 0.58 m: r_T is 1.5 - 0.58
  assert got[2, 2] == pytest.approx(1.5 - (0.45 + (np.hypot(1.0, 0.5) - 0.45) * 0.2), abs=1e-5)


def test_the_still_base_reward_counts_only_at_the_target():
  """--box.w-stand (beyond the paper): r_stand = 1_B->T exp(-|v_xy|^2 / stand_scale^2) is 1 for the
  still robot at the target (world 1), exp(-2) for the one stepping at 0.28 m/s there (world 3) and
  0 away from it; with a weight it adds w x r_stand to the reward and changes no other term."""
  off, reward_off = _rewards(PARAMS)
  on, reward_on = _rewards(PARAMS, {**WEIGHTS, "stand": 0.5})
  np.testing.assert_array_equal(on, off)
  np.testing.assert_allclose(on[:, 7], [0.0, 1.0, 0.0, np.exp(-2.0)], rtol=1e-5, atol=1e-7)
  np.testing.assert_allclose(reward_on - reward_off, 0.5 * on[:, 7], rtol=1e-5, atol=1e-6)
  wide, _ = _rewards({**PARAMS, "stand_scale": 0.4})
  assert wide[3, 7] == pytest.approx(np.exp(-0.5), rel=1e-5)


def _box_drop(box, target, force, steps, grace=0):
  """c_BT (n, 2) of box_constraint_kernel and the at-target run lengths it leaves (n,)."""
  n = len(box)
  c = wp.zeros((n, 3), dtype=float, device="cpu")
  o = layout_of(("other", 1), ("box_drop", 2)).offsets(box_k.BoxConstraintOffsets, partial=True)
  run = i32(steps)
  params = make_struct(box_k.BoxParams, **{**PARAMS, "grace_steps": grace})
  launch(box_k.box_constraint_kernel, n, [params, _vec3(box), _vec3(target), f32(force), run, o, c])
  return c.numpy()[:, 1:], run.numpy()


def test_the_box_dropping_constraint_is_the_hand_force_at_the_target():
  _, _, _, _, box, target, force = _worlds()
  c, run = _box_drop(box, target, force, np.zeros(4))
  at = (np.linalg.norm(target - box, axis=1) < PARAMS["at_target"]).astype(np.float32)
  np.testing.assert_allclose(c, at[:, None] * force - PARAMS["drop_force_lim"], rtol=1e-6)
  assert (c[1] > 0).all() and (c[[0, 2, 3]] <= 0).all()  # only pushing at the target violates
  np.testing.assert_array_equal(run, at)


def test_a_release_grace_lets_the_box_be_held_at_the_target_for_its_steps():
  """--box.release-grace: with grace_steps 3, c_BT counts from the 4th step in a row at the target;
  a step away restarts the run. Steps of one world holding with 20 N, against a numpy twin."""
  at = np.array([1, 1, 1, 1, 1, 0, 1, 1, 1, 1], bool)
  target = np.zeros(3)
  steps, want_run, want_on = np.zeros(1), 0, []
  for k, here in enumerate(at):
    box = target + [0.0, 0.0, 0.02 if here else 0.2]
    c, steps = _box_drop(box[None], target[None], np.array([[20.0, 20.0]]), steps, grace=3)
    want_run = want_run + 1 if here else 0
    want_on.append(want_run > 3)
    assert steps[0] == want_run, k
    np.testing.assert_allclose(c[0], (20.0 if want_on[-1] else 0.0) - PARAMS["drop_force_lim"], rtol=1e-6)
  assert want_on == [False, False, False, True, True, False, False, False, False, True]


def _scaled(d, d0, trained, near, far):
  """The numpy twin of scaled_distance (Fig. 5)."""
  if d0 <= trained or d <= near:
    return d
  if d >= d0 - far:
    return d - (d0 - trained)
  return near + (d - near) * (trained - far - near) / (d0 - far - near)


@wp.kernel
def _scaled_kernel(
  d: wp.array(dtype=float), d0: float, trained: float, near: float, far: float, out: wp.array(dtype=float)
):
  i = wp.tid()
  out[i] = box_k.scaled_distance(d[i], d0, trained, near, far)


@pytest.mark.parametrize(
  "d0, trained, near, far, middle",
  [(4.0, 1.6, 0.6, 0.4, (1.2, 0.6)), (3.0, 1.2, 0.45, 0.3, (0.9, 0.45))],
  ids=["the paper's H1 example", "scaled for the G1 (x 0.75)"],
)
def test_long_distance_rescaling_of_fig_5(d0, trained, near, far, middle):
  d = np.linspace(0.0, d0, 401)
  out = wp.zeros(len(d), dtype=float, device="cpu")
  launch(_scaled_kernel, len(d), [f32(d), d0, trained, near, far, out])
  got = out.numpy()
  np.testing.assert_allclose(got, [_scaled(x, d0, trained, near, far) for x in d], atol=1e-5)
  # the paper's example: [0.6, 3.6] m flattened to [0.6, 1.2] m, the whole way to 1.6 m
  top, bottom = middle
  assert _scaled(d0 - far, d0, trained, near, far) == pytest.approx(top)
  assert _scaled(near, d0, trained, near, far) == pytest.approx(bottom)
  assert got[-1] == pytest.approx(trained, abs=1e-5) and np.all(np.diff(got) >= -1e-6)  # monotone, ends in range
  assert np.allclose(got[d <= near], d[d <= near], atol=1e-6)  # the drop-off kept 1:1
  short = wp.zeros(len(d), dtype=float, device="cpu")
  launch(_scaled_kernel, len(d), [f32(d), 1.0, trained, near, far, short])  # a trained-range target: unchanged
  np.testing.assert_allclose(short.numpy(), d, atol=1e-6)


def test_box_observations_in_the_waist_frame():
  yaw, qpos, _, hands, box, target, _ = _worlds()
  lay = layout_of(("proprio", 4)) + box_k.observation_layout()
  obs = wp.zeros((4, lay.size), dtype=float, device="cpu")
  start = np.full(4, 3.0, np.float32)  # 3 m transports: v_B->T is rescaled where it is long
  launch(
    box_k.box_observation_kernel,
    4,
    [1.2, 0.45, 0.3, f32(qpos), _vec3(hands), _vec3(box), _vec3(target), f32(start),
     lay.offsets(box_k.BoxObsOffsets, partial=True), obs],
  )  # fmt: skip
  o = obs.numpy()
  for w in range(4):
    c, s = np.cos(yaw[w]), np.sin(yaw[w])
    to_waist = lambda v, c=c, s=s: np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]])  # noqa: E731
    bt = target[w] - box[w]
    d = np.linalg.norm(bt)
    np.testing.assert_allclose(
      o[w, lay["box_to_target"]], to_waist(bt * _scaled(d, 3.0, 1.2, 0.45, 0.3) / d), atol=1e-5
    )
    np.testing.assert_allclose(o[w, lay["left_hand_to_box"]], to_waist(box[w] - hands[w, 0]), atol=1e-5)
    np.testing.assert_allclose(o[w, lay["right_hand_to_box"]], to_waist(box[w] - hands[w, 1]), atol=1e-5)
    for block, point in (("heading_to_box", box[w]), ("heading_to_target", target[w])):
      v = to_waist(point - qpos[w, :3])
      assert o[w, lay[block]][0] == pytest.approx(np.arctan2(v[1], v[0]), abs=1e-5)
  assert np.all(o[:, lay["proprio"]] == 0)  # the locomotion blocks are another kernel's


def _scene(**over):
  """A BoxScene for hand-made worlds of a free base and a free box: qpos (n, 14), qvel (n, 12)."""
  args = dict(box_qadr=7, box_dadr=6, box_body=0, start_pillar=0, target_pillar=1, hand_site=wp.vec2i(0, 1),
              hand_touch=wp.vec2i(0, 1), pillar_height=0.675, hold=wp.vec3(0.26, 0.0, 0.0),
              target_radius=0.83, long_share=0.0, long_radius=3.0, move_share=0.0, moves=2, switch_radius=0.4)  # fmt: skip
  args.update(over)
  return make_struct(box_k.BoxScene, **args)


def _reset(scene, n, fixed=None, half=None, variety=1):
  """Every world reset at the origin facing +x, its box's half side half[w] (default 0.1 m), the
  shares on with `variety`; returns (target xy (n, 2), d0 (n,), moves (n,)), or with `half` (target
  (n, 3), box qpos (n, 3))."""
  halves = np.full(n, 0.1, np.float32) if half is None else np.asarray(half, np.float32)
  qpos = np.zeros((n, 14), np.float32)
  qpos[:, 3] = 1.0
  polar = np.zeros((n, 2), np.float32) if fixed is None else np.tile(np.asarray(fixed, np.float32), (n, 1))
  mocap, q = wp.zeros((n, 2), dtype=wp.vec3, device="cpu"), f32(qpos)
  target, start, moves = (wp.zeros(n, dtype=wp.vec3, device="cpu"), wp.zeros(n, dtype=float, device="cpu"),
                          wp.zeros(n, dtype=int, device="cpu"))  # fmt: skip
  launch(
    box_k.box_reset_kernel,
    n,
    [3, scene, f32(halves), i32([int(fixed is not None)]), wp.array(polar, dtype=wp.vec2, device="cpu"), i32([variety]),
     i32([5]), i32(np.ones(n)), q, wp.zeros((n, 12), dtype=float, device="cpu"), mocap, target, start, moves],
  )  # fmt: skip
  if half is not None:
    return target.numpy(), q.numpy()[:, 7:10]
  return target.numpy()[:, :2], start.numpy(), moves.numpy()


def test_a_reset_draws_long_and_moving_targets_in_their_shares():
  n = 400
  xy, d0, moves = _reset(_scene(), n)  # the paper's: every target 0.83 m behind, none moves
  np.testing.assert_allclose(np.linalg.norm(xy, axis=1), 0.83, atol=1e-5)
  assert np.all(moves == 0) and np.all(xy[:, 0] <= 1e-5)
  xy, d0, moves = _reset(_scene(long_share=0.5, move_share=0.25), n)
  radius = np.linalg.norm(xy, axis=1)
  far = radius > 0.83 + 1e-4
  assert 0.4 < far.mean() < 0.6 and radius.max() <= 3.0 + 1e-5 and radius[far].min() < 1.2 and radius.max() > 2.7
  assert np.all(xy[:, 0] <= 1e-5)  # still on the half circle behind the robot
  np.testing.assert_allclose(d0, np.linalg.norm(xy - [0.26, 0.0], axis=1), atol=1e-5)  # from the box's start
  assert set(np.unique(moves)) == {0, 2} and 0.15 < (moves == 2).mean() < 0.35
  assert abs(np.corrcoef(far, moves == 2)[0, 1]) < 0.2  # drawn apart
  xy, _, moves = _reset(_scene(long_share=1.0, move_share=1.0), 50, variety=0)  # before --box.variety-from
  np.testing.assert_allclose(np.linalg.norm(xy, axis=1), 0.83, atol=1e-5)
  assert np.all(moves == 0)
  xy, _, moves = _reset(_scene(long_share=1.0, move_share=1.0), 8, fixed=(3.0, np.pi))  # an evaluation's target
  np.testing.assert_allclose(xy, np.tile([-3.0, 0.0], (8, 1)), atol=1e-5)
  assert np.all(moves == 0)  # the evaluation moves its own waypoints


def test_a_reset_rests_each_worlds_box_on_its_pillars_by_its_own_size():
  """--box.size-range: the box's centre on the start pillar and the target's are half that
  world's side above the pillar's top."""
  half = np.array([0.05, 0.08, 0.1, 0.12], np.float32)
  target, box = _reset(_scene(), 4, half=half)
  np.testing.assert_allclose(target[:, 2], 0.675 + half, atol=1e-6)
  np.testing.assert_allclose(box[:, 2], 0.675 + half, atol=1e-6)
  np.testing.assert_allclose(box[:, :2], np.tile([0.26, 0.0], (4, 1)), atol=1e-6)


def test_a_moving_target_moves_on_once_the_box_is_near():
  """Four worlds: no move left (box near), one left (box near), two left (box far), one left (box
  0.39 m away in xy, 0.5 m above). Only the near ones move, each to [0.83, 3.0] m from the box
  within +-90 degrees of the way it came, its pillar with it; d0 is the new distance."""
  scene = _scene()
  box = np.array([[0.0, 0.0, 0.8], [1.0, 1.0, 0.8], [2.0, 0.0, 0.8], [0.0, 2.0, 0.3]], np.float32)
  target = box + np.array([[0.1, 0.0, 0.0], [-0.2, 0.2, 0.0], [1.0, 0.0, 0.0], [0.0, 0.39, 0.5]], np.float32)
  moves = i32([0, 1, 2, 1])
  tgt, start = _vec3(target), f32(np.full(4, 9.0))
  mocap = wp.zeros((4, 2), dtype=wp.vec3, device="cpu")
  half = f32([0.1, 0.06, 0.1, 0.12])  # each world's box's half side, m
  for step in range(3):  # it moves once: the new target is out of reach
    launch(box_k.box_move_target_kernel, 4, [11, scene, half, i32([step]), _vec3(box), moves, tgt, start, mocap])
  got, d0, left, pillar = tgt.numpy(), start.numpy(), moves.numpy(), mocap.numpy()[:, 1]
  np.testing.assert_array_equal(left, [0, 0, 2, 0])
  for w in (0, 2):  # unmoved
    np.testing.assert_allclose(got[w], target[w])
    np.testing.assert_allclose(pillar[w], 0.0)
    assert d0[w] == 9.0
  for w in (1, 3):
    away = got[w, :2] - box[w, :2]
    came = target[w, :2] - box[w, :2]
    assert 0.83 - 1e-4 <= np.linalg.norm(away) <= 3.0 + 1e-4
    cos = away @ came / (np.linalg.norm(away) * np.linalg.norm(came))
    assert cos >= -1e-5  # within +-pi/2 of the way to the old target
    assert got[w, 2] == pytest.approx(0.675 + half.numpy()[w])  # where this world's box rests on the pillar
    np.testing.assert_allclose(pillar[w], [got[w, 0], got[w, 1], 0.675 / 2], atol=1e-6)
    assert d0[w] == pytest.approx(np.linalg.norm(got[w] - box[w]), rel=1e-5)


@pytest.mark.parametrize("on", [0, 1])
def test_the_variety_kernel_gives_reset_worlds_their_drawn_box_once_on(on):
  """box_variety_kernel against numpy on 3 worlds of 2 geoms and 2 bodies (the box: geom 1, body 1):
  with the gate on, the reset worlds 0 and 2 get their drawn side (half extents, bounding sphere,
  aabb, a solid cube's inertia m s^2 / 6, box_half) and sliding friction (the torsional and rolling
  parts kept); world 1 and the other geom and body are untouched; with the gate off nothing is."""
  n, side, grip = 3, np.array([0.12, 0.2, 0.16]), np.array([0.45, 0.8, 0.6])
  size0, rb0 = np.full((n, 2, 3), 0.095), np.full((n, 2), 0.3)
  aabb0, inertia0 = np.full((n, 2, 2, 3), 0.07), np.full((n, 2, 3), 0.01)
  fric0 = np.tile([1.0, 0.005, 0.0001], (n, 2, 1))
  half0 = np.full(n, 0.095)
  arrays = [f32(half0), f32(size0, wp.vec3), f32(rb0), f32(aabb0, wp.vec3), f32(inertia0, wp.vec3), f32(fric0, wp.vec3)]
  variety = make_struct(box_k.BoxVariety, geom=1, body=1, mass=1.5, sizes=1, grip=1)
  launch(box_k.box_variety_kernel, n, [variety, i32([on]), f32(side), f32(grip), i32([1, 0, 1]), *arrays])
  half, size, rb, aabb, inertia, fric = (a.numpy() for a in arrays)
  want = [x.copy() for x in (half0, size0, rb0, aabb0, inertia0, fric0)]
  for w in (0, 2) if on else ():
    h = side[w] / 2
    want[0][w] = h
    want[1][w, 1] = h
    want[2][w, 1] = np.sqrt(3) * h
    want[3][w, 1] = [[0.0, 0.0, 0.0], [h, h, h]]
    want[4][w, 1] = 1.5 * side[w] ** 2 / 6
    want[5][w, 1, 0] = grip[w]
  for got, ref in zip((half, size, rb, aabb, inertia, fric), want):
    np.testing.assert_allclose(got, ref, rtol=1e-6)
