"""Box transport (paper Sec. VI, Table III) on MuJoCo-Warp state: the task's vectors in the waist
frame, its rewards, the box-dropping constraint and the long-distance rescaling of Fig. 5.

Frames and shapes, per world: positions are world-frame vec3; the waist frame is the base's
heading frame (x forward, y left, z up: yaw only, as the policy sees the ground); hand forces are
the contact force norms of each hand (nworld, 2), left then right. The G1's base link is its
pelvis; its waist joints hold the keyframe, so the pelvis heading is the waist's.

Table III, with the paper's names (H1 scales; BoxParams holds the G1's):
  1_L, 1_R      0 when the hand is farther than `near` from the box; +1 while picking up and
                carrying; -1 once the box is at the target (1_BT = 1), which pushes the hands away
  r_L, r_R      1_L (near - |v_L->B|), 1_R (near - |v_R->B|)
  r_T           carry_offset - |v_B->T|, |v_B->T| as the policy sees it (Fig. 5's rescaling of a
                transport that started farther than the trained range; the true distance otherwise)
  r_BT          1_BT (exp(-(F_L + F_R) / force_scale) + exp(-|q_BT - q| / pose_scale)), q the arm joints
  r_psi         exp(-psi_T^2 / heading_scale), psi_T the target's bearing from the waist, heading-relative
  r_explore     (v_xy / |v_xy|) . (v_B->T,xy / |v_B->T,xy|); once 1_BT = 1, beyond the paper, 0
                (explore_at_target 1) or its most, 1 (explore_at_target 2)
  c_BT          1_BT F_L - drop_force_lim, 1_BT F_R - drop_force_lim   (soft: let go at the target);
                beyond the paper, 1_BT there may wait grace_steps steps at the target (a hold's grace)
"""

import warp as wp

from catwarp.kernels.locomotion import heading_frame

wp.set_module_options({"enable_backward": False})  # forward only: no adjoint code to compile


@wp.struct
class BoxParams:
  """The task's scales (catwarp.tasks.box documents each)."""

  near: float  # hand-to-box distance under which a hand's indicator is on, m
  at_target: float  # box-to-target distance under which 1_BT = 1, m
  carry_offset: float  # the constant of r_T, m
  force_scale: float  # N
  pose_scale: float  # rad
  heading_scale: float  # rad^2
  drop_force_lim: float  # N
  trained: float  # Fig. 5: the box-to-target distances seen in training, m
  keep_near: float  # Fig. 5: the drop-off part kept 1:1, m
  keep_far: float  # Fig. 5: the pick-up part kept 1:1, m
  explore_at_target: int  # r_explore with the box at the target: 0 Table III's, 1 zero, 2 one (its most)
  grace_steps: int  # c_BT counts once the box has been at the target for more steps than this (0: at once)
  stand_scale: float  # r_stand's base speed scale, m/s


@wp.struct
class BoxRewardWeights:
  hands: float
  carry: float
  drop: float
  heading: float
  explore: float
  stand: float  # beyond the paper (0: Table III's reward)


@wp.struct
class BoxTerms:
  """Where box_reward_kernel writes each term (Table III's and r_stand) in its terms buffer (nworld, >= 8)."""

  r_left: int
  r_right: int
  r_carry: int
  r_drop: int
  r_heading: int
  r_explore: int
  r_stand: int
  box_at_target: int


@wp.struct
class BoxObsOffsets:
  """Where box_observation_kernel writes its blocks (the task's observation Layout fills it)."""

  box_to_target: int
  left_hand_to_box: int
  right_hand_to_box: int
  heading_to_box: int
  heading_to_target: int


@wp.struct
class BoxConstraintOffsets:
  box_drop: int  # 2 elements: left hand, right hand


@wp.func
def to_waist(v: wp.vec3, c: float, s: float) -> wp.vec3:
  """A world-frame vector in the waist (heading) frame."""
  return wp.vec3(c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2])


@wp.func
def wrap_angle(a: float) -> float:
  """a in (-pi, pi]."""
  return wp.atan2(wp.sin(a), wp.cos(a))


@wp.func
def scaled_distance(d: float, d0: float, trained: float, keep_near: float, keep_far: float) -> float:
  """Fig. 5: the box-to-target distance d of a transport that started d0 away, mapped into the
  trained range [0, trained]: unchanged when d0 <= trained; otherwise the last keep_near m (the
  drop-off) and the first keep_far m (the pick-up) of the way are kept 1:1 and the middle is
  compressed linearly. Monotone and continuous in d."""
  if d0 <= trained:
    return d
  if d <= keep_near:
    return d
  if d >= d0 - keep_far:
    return d - (d0 - trained)
  return keep_near + (d - keep_near) * (trained - keep_far - keep_near) / (d0 - keep_far - keep_near)


@wp.kernel
def box_reward_kernel(
  # Model:
  params: BoxParams,
  weights: BoxRewardWeights,
  arm_qadr: wp.array(dtype=int),
  q_drop: wp.array(dtype=float),
  # Data in:
  qpos_in: wp.array2d(dtype=float),
  qvel_in: wp.array2d(dtype=float),
  hand_pos_in: wp.array2d(dtype=wp.vec3),
  box_pos_in: wp.array(dtype=wp.vec3),
  target_pos_in: wp.array(dtype=wp.vec3),
  start_distance_in: wp.array(dtype=float),
  hand_force_in: wp.array2d(dtype=float),
  # Out:
  reward_out: wp.array(dtype=float),
  t: BoxTerms,
  terms_out: wp.array2d(dtype=float),
):
  """Per world: every Table III reward term into terms_out at t's columns (and 1_BT), and their
  weighted sum into reward_out. arm_qadr (narm,) addresses the arm joints in qpos, q_drop (narm,)
  is the arms-spread pose q_B->T; start_distance (nworld,) is each transport's d0 (Fig. 5)."""
  w = wp.tid()
  yaw, c, s = heading_frame(qpos_in[w, 3], qpos_in[w, 4], qpos_in[w, 5], qpos_in[w, 6])
  box = box_pos_in[w]
  bt = target_pos_in[w] - box
  at_target = float(wp.length(bt) < params.at_target)
  near = params.near
  indicator = float(1.0)
  if at_target > 0.0:
    indicator = -1.0
  r_hand = wp.vec2()
  force = float(0.0)
  for h in range(2):
    d = wp.length(box - hand_pos_in[w, h])
    on = float(d <= near)
    r_hand[h] = on * indicator * (near - d)
    force += hand_force_in[w, h]
  # the distance the policy sees: a long transport's stays in the trained range, so r_T does too
  seen = scaled_distance(wp.length(bt), start_distance_in[w], params.trained, params.keep_near, params.keep_far)
  r_carry = params.carry_offset - seen
  pose = float(0.0)
  for k in range(arm_qadr.shape[0]):
    e = qpos_in[w, arm_qadr[k]] - q_drop[k]
    pose += e * e
  r_drop = at_target * (wp.exp(-force / params.force_scale) + wp.exp(-wp.sqrt(pose) / params.pose_scale))
  to_target = target_pos_in[w] - wp.vec3(qpos_in[w, 0], qpos_in[w, 1], qpos_in[w, 2])
  psi_t = wrap_angle(wp.atan2(to_target[1], to_target[0]) - yaw)
  r_heading = wp.exp(-psi_t * psi_t / params.heading_scale)
  vxy = wp.vec2(qvel_in[w, 0], qvel_in[w, 1])
  bxy = wp.vec2(bt[0], bt[1])
  r_explore = float(0.0)
  if wp.length(vxy) > 1.0e-6 and wp.length(bxy) > 1.0e-6:
    r_explore = wp.dot(vxy, bxy) / (wp.length(vxy) * wp.length(bxy))
  if at_target > 0.0 and params.explore_at_target == 1:
    r_explore = 0.0
  elif at_target > 0.0 and params.explore_at_target == 2:
    r_explore = 1.0
  # beyond the paper: a still base once the box is at the target (Table III pays for none)
  r_stand = at_target * wp.exp(-wp.dot(vxy, vxy) / (params.stand_scale * params.stand_scale))
  terms_out[w, t.r_left] = r_hand[0]
  terms_out[w, t.r_right] = r_hand[1]
  terms_out[w, t.r_carry] = r_carry
  terms_out[w, t.r_drop] = r_drop
  terms_out[w, t.r_heading] = r_heading
  terms_out[w, t.r_explore] = r_explore
  terms_out[w, t.r_stand] = r_stand
  terms_out[w, t.box_at_target] = at_target
  reward_out[w] = (
    weights.hands * (r_hand[0] + r_hand[1])
    + weights.carry * r_carry
    + weights.drop * r_drop
    + weights.heading * r_heading
    + weights.explore * r_explore
    + weights.stand * r_stand
  )


@wp.kernel
def box_constraint_kernel(
  # Model:
  params: BoxParams,
  # Data in:
  box_pos_in: wp.array(dtype=wp.vec3),
  target_pos_in: wp.array(dtype=wp.vec3),
  hand_force_in: wp.array2d(dtype=float),
  # In/out:
  at_target_steps_inout: wp.array(dtype=int),
  # Out:
  o: BoxConstraintOffsets,
  c_out: wp.array2d(dtype=float),
):
  """Per world: c_BT for each hand (the box_drop block, left then right): 1_BT F - drop_force_lim
  (with 1_BT = 0 it is -drop_force_lim: satisfied), where 1_BT counts once the box has been at the
  target for more than params.grace_steps steps in a row (at_target_steps: that run's length, this
  step included, 0 away from the target; a reset world's box starts away, so it restarts there)."""
  w = wp.tid()
  steps = int(0)
  if wp.length(target_pos_in[w] - box_pos_in[w]) < params.at_target:
    steps = at_target_steps_inout[w] + 1
  at_target_steps_inout[w] = steps
  at_target = float(steps > params.grace_steps)
  for h in range(2):
    c_out[w, o.box_drop + h] = at_target * hand_force_in[w, h] - params.drop_force_lim


@wp.kernel
def box_observation_kernel(
  # Model:
  trained: float,
  keep_near: float,
  keep_far: float,
  # Data in:
  qpos_in: wp.array2d(dtype=float),
  hand_pos_in: wp.array2d(dtype=wp.vec3),
  box_pos_in: wp.array(dtype=wp.vec3),
  target_pos_in: wp.array(dtype=wp.vec3),
  start_distance_in: wp.array(dtype=float),
  # Out:
  o: BoxObsOffsets,
  obs_out: wp.array2d(dtype=float),
):
  """Per world, in the waist frame: v_B->T (3, rescaled as in Fig. 5 for a transport that started
  start_distance away), v_L->B (3), v_R->B (3), and the bearings of the box and of the target
  from the waist relative to its heading, psi_B and psi_T (rad)."""
  w = wp.tid()
  yaw, c, s = heading_frame(qpos_in[w, 3], qpos_in[w, 4], qpos_in[w, 5], qpos_in[w, 6])
  box = box_pos_in[w]
  bt = target_pos_in[w] - box
  d = wp.length(bt)
  scale = float(1.0)
  if d > 1.0e-6:
    scale = scaled_distance(d, start_distance_in[w], trained, keep_near, keep_far) / d
  v = to_waist(bt * scale, c, s)
  left = to_waist(box - hand_pos_in[w, 0], c, s)
  right = to_waist(box - hand_pos_in[w, 1], c, s)
  base = wp.vec3(qpos_in[w, 0], qpos_in[w, 1], qpos_in[w, 2])
  to_box = box - base
  to_target = target_pos_in[w] - base
  for j in range(3):
    obs_out[w, o.box_to_target + j] = v[j]
    obs_out[w, o.left_hand_to_box + j] = left[j]
    obs_out[w, o.right_hand_to_box + j] = right[j]
  obs_out[w, o.heading_to_box] = wrap_angle(wp.atan2(to_box[1], to_box[0]) - yaw)
  obs_out[w, o.heading_to_target] = wrap_angle(wp.atan2(to_target[1], to_target[0]) - yaw)


def observation_layout():
  """The box task's own observation blocks (after the locomotion ones, in place of the command)."""
  from catwarp.kernels.layout import layout_of

  return layout_of(
    ("box_to_target", 3), ("left_hand_to_box", 3), ("right_hand_to_box", 3), ("heading_to_box", 1),
    ("heading_to_target", 1),
  )  # fmt: skip


@wp.struct
class BoxScene:
  """Where the scene's parts are: the box's free joint in qpos/qvel, its body, the two pillars'
  mocap ids, the hands' sites and touch sensors."""

  box_qadr: int
  box_dadr: int
  box_body: int
  start_pillar: int  # mocap id
  target_pillar: int
  hand_site: wp.vec2i  # left, right
  hand_touch: wp.vec2i  # sensordata addresses
  pillar_height: float  # m
  hold: wp.vec3  # the box's centre in the base's heading frame at reset, m (its z: above the ground)
  target_radius: float  # the target pillar's distance from the base at reset, m
  long_share: float  # the share of resets whose target is farther: uniform in [target_radius, long_radius]
  long_radius: float  # m
  move_share: float  # the share of resets whose target moves on (box_move_target_kernel), `moves` times
  moves: int
  switch_radius: float  # a moving target moves on once the box is this close to it (xy), m


@wp.func
def place_target(
  scene: BoxScene,
  w: int,
  half: float,
  box: wp.vec3,
  tx: float,
  ty: float,
  mocap_pos_out: wp.array2d(dtype=wp.vec3),
  target_pos_out: wp.array(dtype=wp.vec3),
  start_distance_out: wp.array(dtype=float),
):
  """World w's target pillar at (tx, ty); the target where a box of half side `half` rests on it;
  the transport's start distance from the box (Fig. 5's d0)."""
  mocap_pos_out[w, scene.target_pillar] = wp.vec3(tx, ty, 0.5 * scene.pillar_height)
  target = wp.vec3(tx, ty, scene.pillar_height + half)
  target_pos_out[w] = target
  start_distance_out[w] = wp.length(target - box)


@wp.kernel
def box_reset_kernel(
  # Model:
  seed: int,
  scene: BoxScene,
  box_half: wp.array(dtype=float),
  target_fixed_on: wp.array(dtype=int),
  target_polar: wp.array(dtype=wp.vec2),
  variety_on: wp.array(dtype=int),
  # In:
  step_counter: wp.array(dtype=int),
  mask_in: wp.array(dtype=int),
  # In/out (the robot already reset this step):
  qpos_inout: wp.array2d(dtype=float),
  qvel_inout: wp.array2d(dtype=float),
  # Out:
  mocap_pos_out: wp.array2d(dtype=wp.vec3),
  target_pos_out: wp.array(dtype=wp.vec3),
  start_distance_out: wp.array(dtype=float),
  moves_left_out: wp.array(dtype=int),
):
  """For each reset world: the box between the hands of the robot (at `hold` in its heading frame),
  resting on the start pillar under it (box_half: each world's half side, m); the target pillar on
  the half circle behind the robot (bearing uniform in [pi/2, 3pi/2] from its heading,
  target_radius away; in a long_share of resets uniform in [target_radius, long_radius] away), or
  with target_fixed_on[0] (evaluation) at each world's target_polar (distance, bearing from the
  heading); the target, where the box's centre rests on it; the transport's start distance (Fig. 5's
  d0); how often the target will move on (`moves` in a move_share of resets, 0 otherwise and in
  evaluation). Both shares apply only with variety_on[0] (--box.variety-from: 0 before it)."""
  w = wp.tid()
  if mask_in[w] == 0:
    return
  yaw, c, s = heading_frame(qpos_inout[w, 3], qpos_inout[w, 4], qpos_inout[w, 5], qpos_inout[w, 6])
  bx = qpos_inout[w, 0]
  by = qpos_inout[w, 1]
  h = scene.hold
  box = wp.vec3(bx + c * h[0] - s * h[1], by + s * h[0] + c * h[1], scene.pillar_height + box_half[w])
  rng = wp.rand_init(seed + 7919 * step_counter[0], 3 * w + 3)
  bearing = yaw + wp.pi * (0.5 + wp.randf(rng))
  radius = scene.target_radius
  u_long, u_radius, u_move = wp.randf(rng), wp.randf(rng), wp.randf(rng)
  on = variety_on[0] != 0
  if on and u_long < scene.long_share:
    radius = scene.target_radius + (scene.long_radius - scene.target_radius) * u_radius
  moves = int(0)
  if on and u_move < scene.move_share:
    moves = scene.moves
  if target_fixed_on[0] != 0:
    radius = target_polar[w][0]
    bearing = yaw + target_polar[w][1]
    moves = 0
  moves_left_out[w] = moves
  mocap_pos_out[w, scene.start_pillar] = wp.vec3(box[0], box[1], 0.5 * scene.pillar_height)
  place_target(scene, w, box_half[w], box, bx + radius * wp.cos(bearing), by + radius * wp.sin(bearing),
               mocap_pos_out, target_pos_out, start_distance_out)  # fmt: skip
  a = scene.box_qadr
  qpos_inout[w, a + 0] = box[0]
  qpos_inout[w, a + 1] = box[1]
  qpos_inout[w, a + 2] = box[2]
  qpos_inout[w, a + 3] = wp.cos(0.5 * yaw)  # the box turned with the robot
  qpos_inout[w, a + 4] = 0.0
  qpos_inout[w, a + 5] = 0.0
  qpos_inout[w, a + 6] = wp.sin(0.5 * yaw)
  for j in range(6):
    qvel_inout[w, scene.box_dadr + j] = 0.0


@wp.struct
class BoxVariety:
  """What box_variety_kernel writes: the box's collider and body, its mass, and which draws apply."""

  geom: int  # the box's collider
  body: int
  mass: float  # kg
  sizes: int  # 1: --box.size-range draws each world's side (the size fields are batched per world)
  grip: int  # 1: --box.grip-friction draws each world's friction (geom_friction is batched per world)


@wp.kernel
def box_variety_kernel(
  # Model:
  variety: BoxVariety,
  variety_on: wp.array(dtype=int),
  side_in: wp.array(dtype=float),
  grip_in: wp.array(dtype=float),
  # In:
  mask_in: wp.array(dtype=int),
  # Out (the batched Model fields, nworld first):
  box_half_out: wp.array(dtype=float),
  geom_size_out: wp.array2d(dtype=wp.vec3),
  geom_rbound_out: wp.array2d(dtype=float),
  geom_aabb_out: wp.array3d(dtype=wp.vec3),
  body_inertia_out: wp.array2d(dtype=wp.vec3),
  geom_friction_out: wp.array2d(dtype=wp.vec3),
):
  """For each reset world once variety_on[0] (--box.variety-from reached): its own box from this
  episode on. side_in (nworld,) is its drawn side, m: the collider's half extents, bounding sphere
  and box (centre, half extents), the body's inertia (a solid cube: mass side^2 / 6 about each axis)
  and box_half_out, which the reset then rests the box by; grip_in (nworld,) its sliding friction.
  A world in its episode keeps the box it has, so no box changes in the hands."""
  w = wp.tid()
  if mask_in[w] == 0 or variety_on[0] == 0:
    return
  g = variety.geom
  if variety.sizes != 0:
    side = side_in[w]
    half = 0.5 * side
    box_half_out[w] = half
    geom_size_out[w, g] = wp.vec3(half, half, half)
    geom_rbound_out[w, g] = wp.sqrt(3.0) * half
    geom_aabb_out[w, g, 0] = wp.vec3(0.0)
    geom_aabb_out[w, g, 1] = wp.vec3(half, half, half)
    i = variety.mass * side * side / 6.0
    body_inertia_out[w, variety.body] = wp.vec3(i, i, i)
  if variety.grip != 0:
    f = geom_friction_out[w, g]
    geom_friction_out[w, g] = wp.vec3(grip_in[w], f[1], f[2])


@wp.kernel
def box_move_target_kernel(
  # Model:
  seed: int,
  scene: BoxScene,
  box_half: wp.array(dtype=float),
  # In:
  step_counter: wp.array(dtype=int),
  box_pos_in: wp.array(dtype=wp.vec3),
  # In/out:
  moves_left_inout: wp.array(dtype=int),
  target_pos_inout: wp.array(dtype=wp.vec3),
  # Out:
  start_distance_out: wp.array(dtype=float),
  mocap_pos_out: wp.array2d(dtype=wp.vec3),
):
  """Fig. 6 in training: in a world with moves left, once the box is within switch_radius (xy) of
  the target, the target and its pillar move on, to a point uniform in [target_radius, long_radius]
  from the box at a bearing within +-pi/2 of the box's way to the old target; that distance is the
  next leg's d0 (Fig. 5), so a far one is rescaled as the evaluation's waypoints are."""
  w = wp.tid()
  if moves_left_inout[w] <= 0:
    return
  box = box_pos_in[w]
  to_target = target_pos_inout[w] - box
  if wp.length(wp.vec2(to_target[0], to_target[1])) >= scene.switch_radius:
    return
  rng = wp.rand_init(seed + 104729 + 7919 * step_counter[0], 5 * w + 1)
  bearing = wp.atan2(to_target[1], to_target[0]) + wp.pi * (wp.randf(rng) - 0.5)
  radius = scene.target_radius + (scene.long_radius - scene.target_radius) * wp.randf(rng)
  place_target(scene, w, box_half[w], box, box[0] + radius * wp.cos(bearing), box[1] + radius * wp.sin(bearing),
               mocap_pos_out, target_pos_inout, start_distance_out)  # fmt: skip
  moves_left_inout[w] = moves_left_inout[w] - 1


@wp.kernel
def box_state_kernel(
  # Model:
  scene: BoxScene,
  only_reset: int,
  # Data in:
  qpos_in: wp.array2d(dtype=float),
  site_xpos_in: wp.array2d(dtype=wp.vec3),
  sensordata_in: wp.array2d(dtype=float),
  done_in: wp.array(dtype=int),
  # Out:
  box_pos_out: wp.array(dtype=wp.vec3),
  hand_pos_out: wp.array2d(dtype=wp.vec3),
  hand_force_out: wp.array2d(dtype=float),
):
  """Per world: the box's centre (from its free joint), the hands' sites and their touch forces (N).
  With only_reset, just reset worlds, their forces zero (the sensors still hold the last step's)."""
  w = wp.tid()
  if only_reset != 0 and done_in[w] == 0:
    return
  a = scene.box_qadr
  box_pos_out[w] = wp.vec3(qpos_in[w, a], qpos_in[w, a + 1], qpos_in[w, a + 2])
  for h in range(2):
    hand_pos_out[w, h] = site_xpos_in[w, scene.hand_site[h]]
    force = sensordata_in[w, scene.hand_touch[h]]
    if only_reset != 0:
      force = 0.0
    hand_force_out[w, h] = force


@wp.kernel
def box_dropped_kernel(
  drop_height: float,
  box_pos_in: wp.array(dtype=wp.vec3),
  dropped_out: wp.array(dtype=int),
  terminated_inout: wp.array(dtype=int),
):
  """A box whose centre fell below drop_height (m) ends the episode, as a fall does; dropped_out
  says which worlds' did this step."""
  w = wp.tid()
  dropped = int(box_pos_in[w][2] < drop_height)
  dropped_out[w] = dropped
  if dropped != 0:
    terminated_inout[w] = 1


@wp.struct
class BoxCriticOffsets:
  """The box task's privileged critic blocks (Table II style)."""

  box_at_target: int
  hand_force: int  # 2: left, right


@wp.kernel
def box_critic_kernel(
  # Model:
  params: BoxParams,
  only_reset: int,
  # Data in:
  box_pos_in: wp.array(dtype=wp.vec3),
  target_pos_in: wp.array(dtype=wp.vec3),
  hand_force_in: wp.array2d(dtype=float),
  done_in: wp.array(dtype=int),
  # Out:
  o: BoxCriticOffsets,
  critic_obs_out: wp.array2d(dtype=float),
):
  """Per world: 1_BT and each hand's contact force norm (N) into the critic's blocks."""
  w = wp.tid()
  if only_reset != 0 and done_in[w] == 0:
    return
  critic_obs_out[w, o.box_at_target] = float(wp.length(target_pos_in[w] - box_pos_in[w]) < params.at_target)
  for h in range(2):
    critic_obs_out[w, o.hand_force + h] = hand_force_in[w, h]
