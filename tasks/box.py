"""Box transport (paper Sec. VI, Table III) for a legged robot with arms: carry a box from one pillar
to another behind the robot with one policy. LeggedTask (tasks/legged.py) without r_vel and without
a command: the policy sees the box-to-target and hand-to-box vectors and the bearings of the box
and the target in its waist frame (kernels/box.py), the critic also whether the box is at the
target and each hand's contact force.

The scene is built on the robot's spec: a cubic box on a free joint, two pillars (mocap bodies, one
pair per world, moved at each reset), a site and a touch sensor on each hand. At a reset the robot
stands in its holding pose (hold_pose), the box between its hands on the start pillar, and the
target pillar is placed at random on the half circle behind it.
"""

from __future__ import annotations

import dataclasses
import sys
from typing import ClassVar, Literal

import mujoco
import mujoco_warp as mjw
import numpy as np
import warp as wp

from catwarp.capabilities import HasCurriculumState, Targeted
from catwarp.config import require, require_finite
from catwarp.env import Metric, TaskBuffers
from catwarp.kernels import box as box_k
from catwarp.kernels import locomotion as loco_k
from catwarp.kernels import privileged as priv_k
from catwarp.kernels.layout import Layout, Term, layout_of, make_struct
from catwarp.robots import spec as robot_spec
from catwarp.robots.description import RobotDescription
from catwarp.tasks.legged import LeggedTask, LocomotionConfig

# The model fields a per-world box side (--box.size-range) batches: the collider's size, bounding
# sphere and box (the broad phase's), the body's inertia.
SIZE_FIELDS = ("geom_size", "geom_rbound", "geom_aabb", "body_inertia")

# --box.explore-at-target's values, in the order of BoxParams.explore_at_target's codes.
EXPLORE_AT_TARGET = ("paper", "off", "max")

# The paper's scene for the H1 (pelvis about 1.04 m); BoxConfig's defaults are these x 0.75.
PAPER_H1_SCENE = {
  "box_side_m": 0.25,
  "pillar_height_m": 0.90,
  "target_radius_m": 1.1,
  "hand_near_m": 0.30,
  "box_side_sweep_m": (0.15, 0.32),
  "long_distance_m": 4.0,
  "trained_distance_m": 1.6,
}


@dataclasses.dataclass
class BoxConfig:
  """The box, the pillars and Table III's scales and weights (the G1's: the H1's x 0.75)."""

  SECTION: ClassVar[str] = "box"

  size: float = 0.19
  """Side of the cubic box, m (the paper's 0.25 m x 0.75)."""
  size_range: tuple[float, float] = (0.0, 0.0)
  """Beyond the paper: each world's box side, uniform in (lo, hi) m, drawn once at the start (its
  mass stays --box.mass, its inertia follows the side): the paper's policy held boxes it was not
  trained on, a policy trained on one side drops the smaller ones. (0, 0): --box.size in every world."""
  mass: float = 1.0
  """Mass of the box, kg."""
  friction: float = 1.0
  """Sliding friction of every contact of the box: its collider has priority over the others (the
  hands', arms', pillars', floor's; all 1.0), so this is the grip's friction."""
  grip_friction: tuple[float, float] = (0.0, 0.0)
  """Beyond the paper: the box's sliding friction per world, uniform in (lo, hi), drawn once at the
  start: the G1 holds the box by pressing it between its hands, so the grip is friction. (0, 0):
  --box.friction in every world."""
  pillar_height: float = 0.675
  """Height of both pillars, m (0.90 m x 0.75)."""
  pillar_side: float = 0.2
  """Side of the pillars' square top, m."""
  target_radius: float = 0.83
  """Distance of the target pillar from the robot at a reset, m (1.1 m x 0.75)."""
  near: float = 0.225
  """A hand farther than this from the box turns its proximity indicator off, m (0.30 m x 0.75)."""
  at_target: float = 0.075
  """The box is at the target (1_B->T = 1) when its centre is this close to the target's, m."""
  carry_offset: float = 1.5
  """The constant of r_T = carry_offset - |v_B->T| (the paper's 2.0 m x 0.75)."""
  force_scale: float = 100.0
  """Contact force scale of the drop reward, N."""
  pose_scale: float = 0.01
  """Arm pose scale of the drop reward, rad."""
  heading_scale: float = 0.5
  """Heading scale of r_psi, rad^2."""
  drop_force_lim: float = 1.0
  """c_B->T: a hand pressing on the box harder than this once the box is at the target violates, N."""
  release_grace: float = 0.0
  """Beyond the paper: how long the box may be held at the target before c_B->T counts, s. 0: at
  once (the paper's), which makes every approach that still holds the box a likely termination: the
  H100 policy of 2026-12-23 held it 10-13 cm off the target, outside at_target, for good."""
  drop_height: float = 0.3
  """A box whose centre falls below this height ends the episode, m."""
  w_hands: float = 1.0
  """Weight of the hand proximity rewards r_L, r_R."""
  w_carry: float = 1.0
  """Weight of the carry reward r_T."""
  w_drop: float = 1.0
  """Weight of the drop reward r_B->T."""
  w_heading: float = 1.0
  """Weight of the waist heading reward r_psi."""
  w_explore: float = 1.0
  """Weight of the exploration reward."""
  w_stand: float = 0.0
  """Beyond the paper: weight of r_stand = 1_B->T exp(-|v_xy|^2 / stand_scale^2), a still base once
  the box is at the target. Table III pays for nothing there but letting go and facing the target:
  the policies of 2026-12-24 walk away after the drop-off or circle the pillar, and one of them
  knocked the box off it after 16 % of its successes (bench/results). 0: the paper's reward."""
  stand_scale: float = 0.2
  """r_stand's base speed scale, m/s: 0.5 at 0.17 m/s, 0.02 at 0.4 m/s."""
  explore_at_target: Literal["paper", "off", "max"] = "paper"
  """The exploration reward once the box is at the target (1_B->T = 1). paper: Table III's term,
  whose direction there is a few centimetres of noise (the first GPU policy kept stepping in loops
  of about 0.4 m after letting go). off: 0 there, so standing costs nothing; but walking to the
  target earns about 1 a step, so the target's edge becomes a step down: the two policies trained
  with it never set the box down (bench/results). max: 1 there, the term's most (beyond the paper):
  no step down at the edge, and nothing to gain by walking once there. Stored as a bool before
  2026-12-24: true is paper, false is off."""
  trained_distance: float = 1.2
  """Fig. 5: the box-to-target distances seen in training, m (1.6 m x 0.75); a longer transport's
  is mapped into [0, trained_distance]."""
  keep_near: float = 0.45
  """Fig. 5: the last part of the way kept 1:1 (the drop-off), m (0.6 m x 0.75)."""
  keep_far: float = 0.3
  """Fig. 5: the first part of the way kept 1:1 (the pick-up), m (0.4 m x 0.75)."""
  long_share: float = 0.0
  """Beyond the paper: the share of resets whose target is farther, uniform in [target_radius,
  long_radius] on the same half circle, the policy seeing its distance rescaled (Fig. 5) as in a
  long transport's evaluation. 0: the paper's training, every target target_radius away."""
  long_radius: float = 3.0
  """The farthest target of long_share and move_share, m (the evaluation's long transport)."""
  move_share: float = 0.0
  """Beyond the paper: the share of resets whose target moves on `moves` times, each time the box
  comes within switch_radius of it, as the evaluation's waypoints do (Fig. 6). 0: the paper's."""
  moves: int = 2
  """How often a moving target moves on in an episode."""
  switch_radius: float = 0.4
  """A moving target (training) or a waypoint (evaluation) moves on once the box is this close to it, m."""
  variety_from: float = 0.0
  """Beyond the paper: the training progress (share of the budget, in [0, 1)) from which the variety
  above applies (--box.long-share, --box.move-share, --box.size-range, --box.grip-friction), each
  world's from its next reset on; before it every world trains the paper's task. 0: from the start.
  All four at once from scratch left the first GPU policy holding the box beside the target and
  never setting it down (bench/results)."""
  variety_at_target: float = 0.0
  """Beyond the paper: the same gate on what the policy does instead of the budget: the variety
  applies once this share of the worlds has the box at the target (1_B->T), read at the last step
  of an iteration's rollout (this rank's worlds). It waits for the drop-off to be learned, however
  long a seed takes. Seed 0 had 0.48 after 3.1 minutes on an H200; resumed from there with the far
  and moving targets, it learned them within 3 more minutes (bench/results). 0: off. With
  --box.variety-from too, whichever comes first."""

  def __post_init__(self) -> None:
    if isinstance(self.explore_at_target, bool):  # a checkpoint's config from before the three values
      self.explore_at_target = "paper" if self.explore_at_target else "off"

  def validate(self) -> None:
    sec = self.SECTION
    require_finite(self, sec)
    require(
      self.explore_at_target in EXPLORE_AT_TARGET, sec, "explore_at_target", f"must be one of {EXPLORE_AT_TARGET}",
      self.explore_at_target,
    )  # fmt: skip
    for name in ("size", "mass", "pillar_height", "pillar_side", "target_radius", "near", "at_target",
                 "force_scale", "pose_scale", "heading_scale", "trained_distance", "stand_scale"):  # fmt: skip
      require(getattr(self, name) > 0, sec, name, "must be > 0", getattr(self, name))
    for name in ("friction", "drop_force_lim", "drop_height", "keep_near", "keep_far", "moves", "release_grace",
                 "w_stand"):  # fmt: skip
      require(getattr(self, name) >= 0, sec, name, "must be >= 0", getattr(self, name))
    for name in ("long_share", "move_share"):
      require(0 <= getattr(self, name) <= 1, sec, name, "must be a share in [0, 1]", getattr(self, name))
    require(self.long_radius >= self.target_radius, sec, "long_radius", "must be >= target_radius", self.long_radius)
    require(
      self.at_target < self.switch_radius < self.target_radius, sec, "switch_radius",
      "must lie between at_target and target_radius", self.switch_radius,
    )  # fmt: skip
    require(
      self.keep_near + self.keep_far < self.trained_distance, sec, "keep_near",
      "must leave room: keep_near + keep_far < trained_distance", (self.keep_near, self.keep_far),
    )  # fmt: skip
    require(self.size < self.pillar_side + 0.2, sec, "size", "must fit on a pillar (< pillar_side + 0.2 m)", self.size)
    lo, hi = self.size_range
    require(
      not self.sizes_randomized or 0 < lo <= hi < self.pillar_side + 0.2, sec, "size_range",
      "must be (0, 0) or (lo, hi) with 0 < lo <= hi < pillar_side + 0.2 m", self.size_range,
    )  # fmt: skip
    lo, hi = self.grip_friction
    require(
      not self.grip_randomized or 0 < lo <= hi, sec, "grip_friction", "must be (0, 0) or (lo, hi) with 0 < lo <= hi",
      self.grip_friction,
    )  # fmt: skip
    require(
      0 <= self.variety_from < 1, sec, "variety_from", "must be a share of the budget in [0, 1)", self.variety_from
    )
    require(
      0 <= self.variety_at_target < 1, sec, "variety_at_target", "must be a share of the worlds in [0, 1)",
      self.variety_at_target,
    )  # fmt: skip
    for name in ("variety_from", "variety_at_target"):
      require(
        getattr(self, name) == 0 or self.varied, sec, name,
        "gates nothing: set --box.long-share, --box.move-share, --box.size-range or --box.grip-friction",
        getattr(self, name),
      )  # fmt: skip

  @property
  def sizes_randomized(self) -> bool:
    """Whether --box.size-range draws the box's side per world (not (0, 0))."""
    return tuple(self.size_range) != (0.0, 0.0)

  @property
  def grip_randomized(self) -> bool:
    """Whether --box.grip-friction draws the box's friction per world (not (0, 0))."""
    return tuple(self.grip_friction) != (0.0, 0.0)

  @property
  def varied(self) -> bool:
    """Whether any of the variety beyond the paper is on (what the gates hold back)."""
    return self.long_share > 0 or self.move_share > 0 or self.sizes_randomized or self.grip_randomized

  @property
  def gated(self) -> bool:
    """Whether the variety waits for a gate (--box.variety-from or --box.variety-at-target)."""
    return self.variety_from > 0 or self.variety_at_target > 0

  def ungated(self) -> BoxConfig:
    """This config with neither gate: for a config whose variety applies from the start (an
    evaluation case) or that has none left to gate."""
    return dataclasses.replace(self, variety_from=0.0, variety_at_target=0.0)


@dataclasses.dataclass(frozen=True)
class Arms:
  """What the box task needs of a robot's upper body: the arm joints the policy drives (left then
  right), the holding pose at a reset and the arms-spread pose q_B->T (joint -> rad), and the hands:
  their bodies and the colliders their touch sensors cover (left, right)."""

  joints: tuple[str, ...]
  hold_pose: tuple[tuple[str, float], ...]
  drop_pose: tuple[tuple[str, float], ...]
  hand_bodies: tuple[str, str]
  hand_geoms: tuple[str, str]


class BoxTask(LeggedTask, Targeted, HasCurriculumState):
  """Table I without r_vel, plus Table III, for `description` with `arms`."""

  warp_modules = LeggedTask.warp_modules + ("catwarp.kernels.box", "catwarp.kernels.privileged")
  metrics = (
    Metric("box_at_target", "atT", "share of world-steps with the box at the target (1_B->T)"),
    Metric("r_carry", "carry", "carry reward r_T = offset - |v_B->T| (the distance as seen, Fig. 5)"),
    Metric("r_drop", "drop", "drop-at-target reward r_B->T"),
    Metric("r_left", "rL", "left hand proximity r_L", console=False),
    Metric("r_right", "rR", "right hand proximity r_R", console=False),
    Metric("r_heading", "psi", "waist heading reward r_psi", console=False),
    Metric("r_explore", "expl", "exploration reward", console=False),
    Metric("r_stand", "stand", "still-base reward r_stand at the target (beyond the paper)", console=False),
  )
  nconmax = 48  # the feet's, the box on its pillar and in the hands
  njmax = 192
  separate_critic_obs = True  # the critic also sees 1_B->T and the hand forces

  def __init__(self, description: RobotDescription, arms: Arms, loco: LocomotionConfig, box: BoxConfig, robot=None,
               name: str = "box"):  # fmt: skip
    box.validate()
    super().__init__(description, loco, robot, name, joints=description.policy_joints + arms.joints)
    require(self.robot.collision == "primitives", "robot", "collision",
            "must be primitives for a box task (its hand sensors sit on the fitted rubber hands)", self.robot.collision)  # fmt: skip
    self.arms, self.box_cfg = arms, box
    # model fields with one row per world (catwarp/env.py)
    self.batched_fields = (("geom_friction",) if box.grip_randomized else ()) + (
      SIZE_FIELDS if box.sizes_randomized else ()
    )
    self.obs_layout = self.proprio_layout + box_k.observation_layout()
    self.critic_layout = (
      self.obs_layout
      + layout_of(("base_lin_vel", 3), ("height_scan", 0))
      + layout_of(("box_at_target", 1), ("hand_force", 2))
    )
    self.layout = Layout(self.layout.terms + (Term("box_drop", 2, hard=False),))

  def mirror_blocks(self, mjm) -> dict:
    """The locomotion blocks' mirrors and the box's: its waist-frame vectors (polar), the two hands'
    vectors swapped, the bearings negated."""
    from catwarp.symmetry import VECTOR, BlockMirror, same

    return {
      **super().mirror_blocks(mjm), "box_to_target": same("box_to_target", VECTOR),
      "left_hand_to_box": BlockMirror("right_hand_to_box", (0, 1, 2), VECTOR),
      "right_hand_to_box": BlockMirror("left_hand_to_box", (0, 1, 2), VECTOR),
      "heading_to_box": same("heading_to_box", (-1.0,)), "heading_to_target": same("heading_to_target", (-1.0,)),
    }  # fmt: skip

  def build_model(self) -> mujoco.MjModel:
    """The robot's spec with the box, the two pillars and the hands' touch sensors; the `stand`
    keyframe in the holding pose."""
    spec = self.description.build_spec(self.robot)
    c = self.box_cfg
    for key in list(spec.keys):
      spec.delete(key)
    for name in ("start_pillar", "target_pillar"):  # moved per world at every reset
      pillar = spec.worldbody.add_body(name=name, mocap=True, pos=[0.0, 0.0, -2.0])
      pillar.add_geom(
        name=f"{name}_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=[c.pillar_side / 2, c.pillar_side / 2, c.pillar_height / 2],
        contype=1, conaffinity=0, rgba=[0.55, 0.45, 0.35, 1],
      )  # fmt: skip
    body = spec.worldbody.add_body(name="box", pos=[0.0, 0.0, 2.0])
    body.add_freejoint(name="box_joint")
    body.add_geom(
      name="box_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=[c.size / 2] * 3, mass=c.mass,
      friction=[c.friction, 0.005, 0.0001], contype=1, conaffinity=3, rgba=[0.85, 0.65, 0.3, 1],
      priority=1,  # its contacts take its friction, not the larger of the two geoms'
    )  # fmt: skip
    geoms, bodies = {g.name: g for g in spec.geoms}, {b.name: b for b in spec.bodies}
    for side, body_name, geom_name in zip(("left", "right"), self.arms.hand_bodies, self.arms.hand_geoms):
      g = geoms[geom_name]  # the touch sensor counts the contacts within 1 cm of the hand's collider
      site = bodies[body_name].add_site(name=f"{side}_hand", pos=g.pos, quat=g.quat, size=np.asarray(g.size) + 0.01)
      site.type = mujoco.mjtGeom.mjGEOM_BOX
      sensor = spec.add_sensor(name=f"{side}_hand_touch", type=mujoco.mjtSensor.mjSENS_TOUCH, objname=f"{side}_hand")
      sensor.objtype = mujoco.mjtObj.mjOBJ_SITE
    pose = {**dict(self.description.default_pose), **dict(self.arms.hold_pose)}
    robot_spec.add_stand_keyframe(spec, pose)
    return spec.compile()

  # -- Task protocol --------------------------------------------------------------------------------

  def setup(self, io: TaskBuffers) -> None:
    super().setup(io)
    mjm, n, c = io.mjm, io.nworld, self.box_cfg
    box_joint = mjm.joint("box_joint").id
    # the box's centre at a reset, in the base's heading frame: between the hands of the holding pose
    d = mujoco.MjData(mjm)
    mujoco.mj_resetDataKeyframe(mjm, d, 0)
    mujoco.mj_kinematics(mjm, d)
    hands = np.array([d.site_xpos[mjm.site(f"{side}_hand").id] for side in ("left", "right")])
    hold = hands.mean(0) - d.qpos[:3]  # the keyframe's heading is 0
    self.scene = make_struct(
      box_k.BoxScene,
      box_qadr=int(mjm.jnt_qposadr[box_joint]),
      box_dadr=int(mjm.jnt_dofadr[box_joint]),
      box_body=mjm.body("box").id,
      start_pillar=int(mjm.body_mocapid[mjm.body("start_pillar").id]),
      target_pillar=int(mjm.body_mocapid[mjm.body("target_pillar").id]),
      hand_site=wp.vec2i(mjm.site("left_hand").id, mjm.site("right_hand").id),
      hand_touch=wp.vec2i(mjm.sensor_adr[mjm.sensor("left_hand_touch").id], mjm.sensor_adr[mjm.sensor("right_hand_touch").id]),
      pillar_height=c.pillar_height,
      hold=wp.vec3(float(hold[0]), float(hold[1]), float(hold[2])),
      target_radius=c.target_radius,
      long_share=c.long_share,
      long_radius=c.long_radius,
      move_share=c.move_share,
      moves=c.moves,
      switch_radius=c.switch_radius,
    )  # fmt: skip
    self.box_params = make_struct(
      box_k.BoxParams, near=c.near, at_target=c.at_target, carry_offset=c.carry_offset, force_scale=c.force_scale,
      pose_scale=c.pose_scale, heading_scale=c.heading_scale, drop_force_lim=c.drop_force_lim,
      trained=c.trained_distance, keep_near=c.keep_near, keep_far=c.keep_far,
      explore_at_target=EXPLORE_AT_TARGET.index(c.explore_at_target), grace_steps=int(round(c.release_grace / io.policy_dt)),
      stand_scale=c.stand_scale,
    )  # fmt: skip
    self.box_weights = make_struct(
      box_k.BoxRewardWeights, hands=c.w_hands, carry=c.w_carry, drop=c.w_drop, heading=c.w_heading, explore=c.w_explore,
      stand=c.w_stand,
    )  # fmt: skip
    drop = dict(self.arms.drop_pose)
    self.arm_qadr = wp.array([mjm.jnt_qposadr[mjm.joint(j).id] for j in self.arms.joints], dtype=int)
    self.q_drop = wp.array(np.array([drop[j] for j in self.arms.joints], np.float32), dtype=float)
    self.box_pos = wp.zeros(n, dtype=wp.vec3)
    self.hand_pos = wp.zeros((n, 2), dtype=wp.vec3)
    self.hand_force = wp.zeros((n, 2), dtype=float)
    self.target_pos = wp.zeros(n, dtype=wp.vec3)
    self.start_distance = wp.zeros(n, dtype=float)
    self.moves_left = wp.zeros(n, dtype=int)  # how often each world's target will still move on
    self.at_target_steps = wp.zeros(n, dtype=int)  # each world's steps in a row with the box at the target
    self.box_dropped = wp.zeros(n, dtype=int)  # 1 where the box fell this step (its episode ends)
    self.target_fixed_on = wp.zeros(1, dtype=int)  # read by the captured graph: set in place
    self.target_polar = wp.zeros(n, dtype=wp.vec2)
    self.terms = self.metrics_layout().offsets(box_k.BoxTerms)
    self.box_obs = self.obs_layout.offsets(box_k.BoxObsOffsets, partial=True)
    self.box_critic = self.critic_layout.offsets(box_k.BoxCriticOffsets, partial=True)
    self.privileged = self.critic_layout.offsets(priv_k.PrivilegedOffsets, partial=True)
    self.box_constraint = self.layout.offsets(box_k.BoxConstraintOffsets, partial=True)
    self.no_scan = wp.zeros(0, dtype=wp.vec2)  # the privileged kernel's base velocity, no height scan
    self.zero_noise = wp.zeros(self.num_obs, dtype=float)  # obs = the critic's actor part, noise-free
    # each world's draws (the same whenever the variety applies); the built box until then
    self.box_size = self._draw_box_size(io)  # (nworld,) m: the side of each world's box once the variety applies
    self.grip_friction: np.ndarray | None = None  # (nworld,): each world's grip friction once it applies
    self.box_half = wp.array(np.full(n, 0.5 * c.size, np.float32), dtype=float)  # in effect: the reset rests by it
    self.drawn_side = wp.array(self.box_size, dtype=float)
    self._grip_draw = self._draw_grip_friction(io)
    self.drawn_grip = wp.array(self._grip_draw, dtype=float)
    box_body = mjm.body("box").id
    self.variety = make_struct(
      box_k.BoxVariety, geom=mjm.geom("box_geom").id, body=box_body, mass=float(mjm.body_mass[box_body]),
      sizes=int(c.sizes_randomized), grip=int(c.grip_randomized),
    )  # fmt: skip
    self.variety_on = wp.zeros(1, dtype=int)  # the gate, read by the captured reset
    self.variety_applied = False
    if not c.gated:
      self._apply_variety(io)
      with io.scoped():  # every world's box from the start, before any reset
        self._vary(io, wp.full(n, 1, dtype=int))

  def _apply_variety(self, io: TaskBuffers) -> None:
    """A gate reached (--box.variety-from, --box.variety-at-target): far and moving targets, each
    world's box side and grip friction, all from each world's next reset on (box_variety_kernel): a
    world in its episode goes on with the box it holds."""
    if self.box_cfg.grip_randomized:
      self.grip_friction = self._grip_draw
    with io.scoped():
      self.variety_on.fill_(1)
    self.variety_applied = True

  def _vary(self, io: TaskBuffers, mask: wp.array) -> None:
    """The variety's box (side and grip) in the worlds of `mask`, once it applies; no launch where
    nothing is drawn (the reset is on the captured step's path)."""
    if not (self.variety.sizes or self.variety.grip):
      return
    m = io.m
    wp.launch(
      box_k.box_variety_kernel,
      io.nworld,
      inputs=[self.variety, self.variety_on, self.drawn_side, self.drawn_grip, mask, self.box_half, m.geom_size,
              m.geom_rbound, m.geom_aabb, m.body_inertia, m.geom_friction],
    )  # fmt: skip

  def set_progress(self, io: TaskBuffers, progress: float) -> None:
    super().set_progress(io, progress)
    c = self.box_cfg
    if self.variety_applied or not c.gated:
      return
    if self.variety_on.numpy()[0]:  # a resume's state.pt opened the device gate: the run's had come
      self._apply_variety(io)
      return
    if c.variety_from > 0 and progress >= c.variety_from:
      why = f"--box.variety-from {c.variety_from:g}"
    elif c.variety_at_target > 0 and (share := self.at_target_share(io)) >= c.variety_at_target:
      why = f"--box.variety-at-target {c.variety_at_target:g} (box at the target in {share:.3f} of the worlds)"
    else:
      return
    self._apply_variety(io)
    print(f"catwarp: {self.name}: {why} reached: the variety beyond the paper applies from each world's "
          "next reset on", file=sys.stderr, flush=True)  # fmt: skip

  def at_target_share(self, io: TaskBuffers) -> float:
    """The share of the worlds whose box is at the target (1_B->T) at the last step written, a host
    copy of one metrics column (what --box.variety-at-target reads once an iteration)."""
    with io.scoped():
      return float(io.metrics.numpy()[:, self.terms.box_at_target].mean())

  # HasCurriculumState: whether the gate came, for a resume on fresh worlds (no state.pt)
  def curriculum_state(self, io: TaskBuffers) -> dict[str, np.ndarray]:
    """{"variety_applied"}: (1,) int32, 1 once the variety applies."""
    return {"variety_applied": np.array([int(self.variety_applied)], np.int32)}

  def restore_curriculum_state(self, io: TaskBuffers, state: dict[str, np.ndarray]) -> str:
    """The variety from the first reset on where the saved run's gate had come; nothing otherwise."""
    if not self.box_cfg.varied:
      return "no variety beyond the paper"
    if int(np.asarray(state.get("variety_applied", [0]))[0]) and not self.variety_applied:
      self._apply_variety(io)
    return "the variety on" if self.variety_applied else "the variety's gate not reached yet"

  def _draw_grip_friction(self, io: TaskBuffers) -> np.ndarray:
    """--box.grip-friction: each world's grip friction (nworld,), uniform in the range (--box.friction
    where it draws none): box_variety_kernel writes it as the box collider's sliding friction in the
    batched geom_friction (nworld, ngeom, 3)."""
    c = self.box_cfg
    if not c.grip_randomized:
      return np.full(io.nworld, c.friction, np.float32)
    lo, hi = c.grip_friction
    return np.random.default_rng(io.seed + 31337).uniform(lo, hi, io.nworld).astype(np.float32)

  def _draw_box_size(self, io: TaskBuffers) -> np.ndarray:
    """--box.size-range: each world's box side (nworld,) m, uniform in the range (--box.size where it
    draws none): box_variety_kernel writes it into the batched geom_size, geom_rbound and geom_aabb
    of the box's collider and the batched body_inertia of its body."""
    c = self.box_cfg
    if not c.sizes_randomized:
      return np.full(io.nworld, c.size, np.float32)
    lo, hi = c.size_range
    return np.random.default_rng(io.seed + 27183).uniform(lo, hi, io.nworld).astype(np.float32)

  def _box_state(self, io: TaskBuffers, only_reset: bool) -> None:
    d = io.d
    wp.launch(
      box_k.box_state_kernel,
      io.nworld,
      inputs=[self.scene, int(only_reset), d.qpos, d.site_xpos, d.sensordata, io.done, self.box_pos, self.hand_pos,
              self.hand_force],
    )  # fmt: skip

  def reward(self, io: TaskBuffers) -> None:
    d = io.d
    self._box_state(io, only_reset=False)
    wp.launch(  # a moving target (--box.move-share) moves on before this step is judged
      box_k.box_move_target_kernel,
      io.nworld,
      inputs=[io.seed, self.scene, self.box_half, io.step_counter, self.box_pos, self.moves_left, self.target_pos,
              self.start_distance, d.mocap_pos],
    )  # fmt: skip
    wp.launch(
      box_k.box_reward_kernel,
      io.nworld,
      inputs=[
        self.box_params, self.box_weights, self.arm_qadr, self.q_drop, d.qpos, d.qvel, self.hand_pos, self.box_pos,
        self.target_pos, self.start_distance, self.hand_force, io.reward, self.terms, io.metrics,
      ],
    )  # fmt: skip
    wp.launch(
      loco_k.torque_reward_kernel,
      io.nworld,
      inputs=[self.joint_params, self.cfg.w_tau, d.actuator_force, self.r_tau, io.reward],
    )

  def evaluate(self, io: TaskBuffers) -> None:
    super().evaluate(io)  # feet, reward(), Table I, falls, the gait clock
    wp.launch(
      box_k.box_constraint_kernel,
      io.nworld,
      inputs=[
        self.box_params,
        self.box_pos,
        self.target_pos,
        self.hand_force,
        self.at_target_steps,
        self.box_constraint,
        io.c,
      ],  # fmt: skip
    )
    wp.launch(
      box_k.box_dropped_kernel,
      io.nworld,
      inputs=[self.box_cfg.drop_height, self.box_pos, self.box_dropped, io.terminated],
    )

  def observe(self, io: TaskBuffers, only_reset: bool) -> None:
    """The actor's inputs into critic_obs (noise-free), then its privileged columns; obs is a copy
    of the actor's part."""
    clean = io.critic_obs
    self._box_state(io, only_reset)
    self.write_observation(io, only_reset, clean)
    k, d = int(only_reset), io.d
    wp.launch(
      priv_k.privileged_kernel,
      io.nworld,
      inputs=[self.ground, self.no_scan, k, d.qpos, d.qvel, io.done, self.privileged, clean],
    )
    wp.launch(
      box_k.box_critic_kernel,
      io.nworld,
      inputs=[self.box_params, k, self.box_pos, self.target_pos, self.hand_force, io.done, self.box_critic, clean],
    )
    wp.launch(
      priv_k.obs_noise_kernel,
      (io.nworld, self.num_obs),
      inputs=[io.seed, k, self.zero_noise, 0, io.step_counter, io.done, clean, io.obs],
    )

  def write_observation(self, io: TaskBuffers, only_reset: bool, out: wp.array) -> None:
    super().write_observation(io, only_reset, out)
    c = self.box_cfg
    wp.launch(
      box_k.box_observation_kernel,
      io.nworld,
      inputs=[c.trained_distance, c.keep_near, c.keep_far, io.d.qpos, self.hand_pos, self.box_pos, self.target_pos,
              self.start_distance, self.box_obs, out],
    )  # fmt: skip

  def reset(self, io: TaskBuffers, mask: wp.array) -> None:
    super().reset(io, mask)
    d = io.d
    self._vary(io, mask)  # the reset worlds' own box once the variety applies, before it is placed
    wp.launch(
      box_k.box_reset_kernel,
      io.nworld,
      inputs=[
        io.seed,
        self.scene,
        self.box_half,
        self.target_fixed_on,
        self.target_polar,
        self.variety_on,
        io.step_counter,
        mask,
        d.qpos,
        d.qvel,
        d.mocap_pos,
        self.target_pos,
        self.start_distance,
        self.moves_left,
      ],  # fmt: skip
    )
    mjw.kinematics(io.m, d)  # the reset worlds' hands and box where they now are, for their first observation

  # -- evaluation ---------------------------------------------------------------------------------

  def set_targets(self, io: TaskBuffers, polar: np.ndarray | None) -> None:
    """From the next reset on, put world i's target at polar[i] = (distance m, bearing rad from the
    robot's heading) (nworld, 2) instead of on the training's half circle; None goes back to it."""
    with io.scoped():
      if polar is not None:
        polar = np.asarray(polar, np.float32)
        if polar.shape != (io.nworld, 2) or not np.all(polar[:, 0] > 0):
          raise ValueError(f"set_targets needs ({io.nworld}, 2) targets (distance > 0, bearing), got {polar.shape}")
        self.target_polar.assign(polar)
      self.target_fixed_on.fill_(int(polar is not None))

  def move_targets(self, io: TaskBuffers, xy: np.ndarray, worlds: np.ndarray | None = None) -> None:
    """Move the targets of `worlds` (default: all) to the world-frame points xy (k, 2) now, with
    their pillars: a waypoint (Fig. 6). The new distance is the transport's d0 for Fig. 5."""
    with io.scoped():
      worlds = np.arange(io.nworld) if worlds is None else np.asarray(worlds)
      target, start = self.target_pos.numpy(), self.start_distance.numpy()
      mocap = io.d.mocap_pos.numpy()
      target[worlds, :2] = xy
      start[worlds] = np.linalg.norm(target[worlds] - self.box_pos.numpy()[worlds], axis=1)
      mocap[worlds, self.scene.target_pillar, :2] = xy
      self.target_pos.assign(target)
      self.start_distance.assign(start)
      io.d.mocap_pos.assign(mocap)

  def targets(self, io: TaskBuffers) -> np.ndarray:
    with io.scoped():
      return self.target_pos.numpy()
