"""Velocity tracking on the rough-terrain grid (paper Sec. V-A) for any legged RobotDescription:
VelocityTask's rewards and constraints, measured above the heightfield tiles of catwarp/terrain.py,
with the terrain curriculum of kernels/curriculum.py choosing each world's tile at every reset, and
the paper's learning features as option sections: pushes, domain randomisation, actor noise and a
privileged critic (Sec. IV-E)."""

from __future__ import annotations

import dataclasses
from typing import Literal

import mujoco
import mujoco_warp as mjw
import numpy as np
import warp as wp

from catwarp.capabilities import HasCurriculumState, TiledTerrain
from catwarp.config import require, require_finite
from catwarp.env import Metric, TaskBuffers
from catwarp.kernels import curriculum as curriculum_k
from catwarp.kernels import privileged as priv_k
from catwarp.kernels import pushes as push_k
from catwarp.kernels.layout import layout_of
from catwarp.randomize import FIELDS, RandomizeConfig, randomize
from catwarp.robots.description import RobotDescription
from catwarp.tasks.velocity import VelocitySections, VelocityTask
from catwarp.terrain import TerrainConfig, TerrainGrid


@dataclasses.dataclass
class CurriculumConfig:
  """How worlds move between the terrain's levels (rows) at each reset."""

  max_init_level: int = 4
  """Worlds start on a level drawn uniformly from 0 to this (capped at the last level)."""
  promote_fraction: float = 0.5
  """A world that ended farther than this x the tile size from its spawn point moves up a level."""
  demote_fraction: float = 0.5
  """A world that covered less than this x its commanded distance moves down a level."""
  kind_shares: tuple[float, ...] = ()
  """Share of the worlds on each kind of --terrain.kinds, in its order (1 1 1 1 2 2 1 on the default
  kinds: twice as many on each stair kind as on any other); empty: equal shares. A world keeps its
  kind for the whole run (kind_columns)."""

  def validate(self) -> None:
    require_finite(self, "curriculum")
    require(self.max_init_level >= 0, "curriculum", "max_init_level", "must be >= 0", self.max_init_level)
    for name in ("promote_fraction", "demote_fraction"):
      require(0 <= getattr(self, name) <= 10, "curriculum", name, "must lie in [0, 10]", getattr(self, name))
    shares = self.kind_shares
    require(not shares or (min(shares) >= 0 and sum(shares) > 0), "curriculum", "kind_shares",
            "must be >= 0 each, with a positive sum", shares)  # fmt: skip


def kind_columns(nworld: int, ncol: int, shares: tuple[float, ...] = ()) -> np.ndarray:
  """(nworld,) int32: the kind column of each world. Equal shares: world i on column i mod ncol.
  Otherwise each column gets its share of the worlds rounded by largest remainder (the counts sum to
  nworld), the worlds in column order."""
  if not shares:
    return (np.arange(nworld) % ncol).astype(np.int32)
  exact = np.asarray(shares, np.float64) / float(sum(shares)) * nworld
  count = np.floor(exact).astype(np.int64)
  count[np.argsort(count - exact, kind="stable")[: nworld - int(count.sum())]] += 1
  return np.repeat(np.arange(ncol), count).astype(np.int32)


@dataclasses.dataclass
class PushConfig:
  """Horizontal kicks during training (kernels/pushes.py)."""

  mode: Literal["off", "schedule", "bernoulli"] = "bernoulli"
  """'schedule' kicks every world every interval_s of its episode; 'bernoulli' kicks each world at
  each step with probability policy_dt / interval_s (the same mean rate); 'off' never."""
  interval_s: float = 8.0
  """Mean seconds between two kicks of a world."""
  strength: float = 0.5
  """Largest kick, m/s (each is uniform in [0, strength], in a random horizontal direction)."""

  def validate(self) -> None:
    require_finite(self, "pushes")
    require(self.mode in push_k.MODES, "pushes", "mode", f"must be one of {', '.join(push_k.MODES)}", self.mode)
    require(self.interval_s > 0, "pushes", "interval_s", "must be > 0", self.interval_s)
    require(0 <= self.strength <= 10, "pushes", "strength", "must lie in [0, 10] m/s", self.strength)


STYLE_TERMS = ("ori", "height", "gait", "clearance", "tilt")
"""Table I's style constraints: the waist's orientation and minimum height, the gait, the feet's
clearance and their tilt during swing."""


@dataclasses.dataclass
class StyleConfig:
  """Where Table I's style constraints (STYLE_TERMS) hold. The paper keeps them on every terrain;
  its reference [10] kept them to flat ground."""

  free_kinds: tuple[str, ...] = ()
  """Kinds of --terrain.kinds on which the style constraints are not enforced: their c is clamped
  to 0 there (no CaT termination, no violation counted, in training and in the suite alike; an
  evaluation gives them back with --task-options="--style.free-kinds"). Empty: every kind."""

  def validate(self) -> None:  # that they are --terrain.kinds entries is checked where both are known
    require(
      len(set(self.free_kinds)) == len(self.free_kinds), "style", "free_kinds", "must be distinct", self.free_kinds
    )


@dataclasses.dataclass
class ObservationConfig:
  """Noise on the actor's inputs and the critic's privileged inputs (paper Sec. IV-E, Table II)."""

  noise: bool = True
  """Add uniform noise to the actor's observation (the critic's copy stays noise-free unless
  critic_noise)."""
  critic_noise: bool = False
  """Give the critic the actor's noisy inputs instead of a clean copy: the paper's baseline
  without its 'unnoisy observations for the critic' feature (Sec. IV-E; bench/ablation.py)."""
  q_noise: float = 0.01
  """Joint position noise, rad (uniform in +-this)."""
  qdot_noise: float = 1.5
  """Joint velocity noise, rad/s."""
  ang_vel_noise: float = 0.2
  """Base angular velocity noise, rad/s."""
  gravity_noise: float = 0.05
  """Projected gravity noise (unit vector components)."""
  lin_vel_noise: float = 0.1
  """Base linear velocity noise, m/s, where the actor reads it (--velocity.actor-lin-vel)."""
  privileged: bool = True
  """Give the critic the paper's privileged observations (Table II: the base's linear velocity, the
  ground's friction, the base's height, each foot's contact force, swing time, height and last
  swing apex) and a height scan of the ground around the base, besides the actor's inputs."""
  scan_size: tuple[float, float] = (1.6, 1.0)
  """Extent of the height scan around the base, m: along its heading, across it."""
  scan_resolution: float = 0.2
  """Spacing of the scan's points, m."""

  def validate(self) -> None:
    require_finite(self, "observation")
    for name in ("q_noise", "qdot_noise", "ang_vel_noise", "gravity_noise", "lin_vel_noise"):
      require(getattr(self, name) >= 0, "observation", name, "must be >= 0", getattr(self, name))
    require(
      len(self.scan_size) == 2 and min(self.scan_size) >= 0,
      "observation",
      "scan_size",
      "must be 2 sizes >= 0 m",
      self.scan_size,
    )
    require(self.scan_resolution > 0, "observation", "scan_resolution", "must be > 0", self.scan_resolution)
    require(not self.critic_noise or self.noise, "observation", "critic_noise", "needs noise on", self.critic_noise)

  def scan_points(self) -> np.ndarray:
    """(nscan, 2) points of the scan in the base's heading frame, x forward, y left, m."""
    axes = [np.linspace(-s / 2, s / 2, int(round(s / self.scan_resolution)) + 1) for s in self.scan_size]
    x, y = np.meshgrid(*axes, indexing="ij")
    return np.stack([x.ravel(), y.ravel()], 1).astype(np.float32)


def pool_for(mjm: mujoco.MjModel) -> int:
  """Contacts per world for a robot on the terrain: one candidate pair for each of its colliders
  (the deepest pit holds all of them in its tile's box), 8 more, rounded up to a multiple of 8. The
  G1 of g1-rough (24 colliders, its arms' left out) gets 32; with its arms (40), 48."""
  robot = (mjm.geom_bodyid != 0) & ((mjm.geom_contype != 0) | (mjm.geom_conaffinity != 0))
  return -(-(int(robot.sum()) + 8) // 8) * 8


CONTACTS_PER_SOLE = 2
"""Contacts a collider on a foot makes at most on the heightfield (one per prism it touches). On the
CPU (bench/results/cpu_20261225_rows), the G1's 8 sole spheres held at most 16 contacts a world
and 64 rows, its 20 with `--robot.sole-spheres 5` 35 and 140 rows: past the 128 rows of the
default, which overflowed worlds in 1742 of a training run's 1895 iterations."""


def rows_for(mjm: mujoco.MjModel, feet: tuple[str, ...], rows: int) -> int:
  """Constraint rows a world for a robot on the terrain: CONTACTS_PER_SOLE contacts for each
  collider on the `feet` bodies, at the rows of a contact (2 (condim - 1) in a pyramidal cone,
  condim in an elliptic one, 1 for a frictionless condim-1 contact), 32 more (the other colliders' contacts, joint limits), rounded up to
  a multiple of 32 and never fewer than `rows` (the task's default). The G1 of g1-rough (8 sole
  spheres) keeps 128; with 5 spheres a side (20), 192."""
  ids = [mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_BODY, name) for name in feet]
  sole = np.isin(mjm.geom_bodyid, ids) & ((mjm.geom_contype != 0) | (mjm.geom_conaffinity != 0))
  condim = mjm.geom_condim[sole]
  per_contact = condim if mjm.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC else 2 * (condim - 1)
  need = CONTACTS_PER_SOLE * int(np.maximum(per_contact, 1).sum()) + 32
  return max(rows, -(-need // 32) * 32)


@dataclasses.dataclass
class RoughSections(VelocitySections):
  """The option sections of a rough-terrain velocity task; a robot's task adds `robot`."""

  terrain: TerrainConfig = dataclasses.field(
    default_factory=lambda: TerrainConfig(fine_kinds=("stairs_down", "stairs_up"))
  )
  """The grid of heightfield tiles (kinds x difficulty levels); the stairs at 0.05 m cells, so that
  a riser is a ramp 0.05 m long rather than 0.1 m."""
  curriculum: CurriculumConfig = dataclasses.field(default_factory=CurriculumConfig)
  """The terrain curriculum."""
  pushes: PushConfig = dataclasses.field(default_factory=PushConfig)
  """Kicks during training."""
  randomize: RandomizeConfig = dataclasses.field(default_factory=RandomizeConfig)
  """Per-world masses, friction and actuator gains."""
  observation: ObservationConfig = dataclasses.field(default_factory=ObservationConfig)
  """Actor noise and the critic's privileged inputs."""
  style: StyleConfig = dataclasses.field(default_factory=StyleConfig)
  """The tile kinds the style constraints are kept off."""

  def with_fixed_command(self, command, resample_s):
    """For evaluation, as VelocitySections', and without the training's random pushes (the suite
    gives its own kicks)."""
    out = super().with_fixed_command(command, resample_s)
    return dataclasses.replace(out, pushes=dataclasses.replace(out.pushes, mode="off"))


class RoughVelocityTask(VelocityTask, TiledTerrain, HasCurriculumState):
  """VelocityTask on the terrain grid: the robot's spec without its floor plus the tiles, the
  ground query over them, the curriculum in reset, pushes after each step and per-world physical
  parameters (catwarp/randomize.py), actor noise and the privileged critic (kernels/privileged.py).
  Adds the metrics terrain_level, push_rate, terrain_share_L<k> (one per level) and
  terrain_level_<kind> (one per kind), the last two families not printed."""

  batched_fields = FIELDS
  warp_modules = VelocityTask.warp_modules + (
    "catwarp.kernels.curriculum", "catwarp.kernels.pushes", "catwarp.kernels.privileged",
  )  # fmt: skip
  metrics = VelocityTask.metrics + (
    Metric("terrain_level", "lvl", "mean terrain level of the worlds (0: easiest)"),
    Metric("push_rate", "push", "share of world-steps that got a kick"),
  )
  nconmax = 48  # a sphere on a heightfield makes several contacts (one per prism it touches)
  """Contacts per world, until build_model sets it from the robot (pool_for). MuJoCo-Warp keeps the
  broadphase's candidate pairs in the same pool, and in the last stairs_up pit the whole robot is
  inside the tile's box: every collider pairs with the tile (39 pairs a world for the G1 with its
  arms' 40 colliders), so a single tile's evaluation overflowed a pool of 32 (bench/README.md,
  "Rough-terrain settings"). Overflow is counted and stops training past run.max_overflow_fraction.
  The narrowphase and the solver launch over the whole pool and the rows: 64:256 trained g1-rough
  4-5 % slower than 32:128."""
  njmax = 128
  """Constraint rows a world, until build_model sets it from the robot's feet (rows_for: at least this)."""

  config_state = {"world_kind": "--curriculum.kind-shares"}
  """Arrays set from the options, which a resumed state must match (Env.load_state_dict)."""

  def __init__(self, description: RobotDescription, sections: RoughSections, name: str = "rough"):
    """`description` the robot; `sections` every option section (a RoughSections with `robot`)."""
    cfg, robot = sections.velocity, sections.robot
    super().__init__(description, cfg, robot, name)
    self.curriculum, self.pushes = sections.curriculum, sections.pushes
    self.randomization, self.observation = sections.randomize, sections.observation
    self.style = sections.style
    o = self.observation
    for part in (self.curriculum, self.pushes, self.randomization, self.observation):
      part.validate()
    # the critic: the actor's inputs noise-free, then (privileged) v_base (3), the height scan and
    # the rest of Table II: friction, base height, per foot its contact force, swing time, height, last apex
    self.scan_xy = o.scan_points() if o.privileged else np.zeros((0, 2), np.float32)
    nf = self.nfeet
    privileged = layout_of(
      ("base_lin_vel", 3), ("height_scan", len(self.scan_xy)), ("friction", 1), ("base_height", 1),
      ("foot_force", 3 * nf), ("foot_swing_time", nf), ("foot_height", nf), ("foot_last_apex", nf),
    ) if o.privileged else layout_of()  # fmt: skip
    self.critic_layout = self.obs_layout + privileged
    self.separate_critic_obs = o.noise
    scale = np.zeros(self.num_obs, np.float32)
    if o.noise:
      for term, value in (
        ("q", o.q_noise),
        ("qdot", o.qdot_noise),
        ("ang_vel", o.ang_vel_noise),
        ("gravity", o.gravity_noise),
        *((("lin_vel", o.lin_vel_noise),) if cfg.actor_lin_vel else ()),
      ):
        scale[self.obs_layout[term]] = value
    self.noise_scale_np = scale
    self.grid = TerrainGrid(sections.terrain)
    ks = self.curriculum.kind_shares
    require(not ks or len(ks) == self.grid.ncol, "curriculum", "kind_shares",
            f"must give one share per --terrain.kinds entry ({', '.join(self.grid.cfg.kinds)})", ks)  # fmt: skip
    free = self.style.free_kinds
    require(set(free) <= set(self.grid.cfg.kinds), "style", "free_kinds",
            f"must name --terrain.kinds entries ({', '.join(self.grid.cfg.kinds)})", free)  # fmt: skip
    shares = tuple(
      Metric(f"terrain_share_L{k}", f"L{k}", f"share of worlds on terrain level {k}", console=False, per_world=False)
      for k in range(self.grid.nrow)
    )
    kind_levels = tuple(
      Metric(f"terrain_level_{kind}", kind, f"mean level of the worlds on {kind} tiles", console=False, per_world=False)
      for kind in self.grid.cfg.kinds
    )
    self.metrics = type(self).metrics + shares + kind_levels  # per iteration in TensorBoard (train/NAME)

  def build_model(self) -> mujoco.MjModel:
    """The robot without its floor, the tiles and their border; the tiles' heights written in."""
    spec = self.description.build_spec(dataclasses.replace(self.robot, floor=False))
    self.grid.add_to_spec(spec)
    mjm = spec.compile()
    self.grid.fill(mjm)
    self.nconmax = pool_for(mjm)
    self.njmax = rows_for(mjm, self.description.feet, type(self).njmax)
    return mjm

  def setup(self, io: TaskBuffers) -> None:
    super().setup(io)
    g, n = self.grid, io.nworld
    self.ground = g.ground(io.m.hfield_data)
    self.tile_centre = wp.array(g.tile_centres(), dtype=wp.vec2)
    self.world_kind, self.kind_weight = wp.zeros(n, dtype=int), wp.zeros(g.ncol, dtype=float)
    self.assign_kinds(kind_columns(n, g.ncol, self.curriculum.kind_shares))
    top = min(self.curriculum.max_init_level, g.nrow - 1)
    levels = np.random.default_rng(io.seed).integers(0, top + 1, size=n).astype(np.int32)
    self.level = wp.array(levels, dtype=int)
    self.walk_steps = wp.zeros(n, dtype=int)
    self.frozen = wp.zeros(1, dtype=int)  # 1 while set_tiles holds every world on its tile
    columns = self.metrics_layout()
    self.level_col, self.push_col = columns.offset("terrain_level"), columns.offset("push_rate")
    self.share_col = columns.offset("terrain_share_L0")  # then one column per level
    self.kind_col = columns.offset(f"terrain_level_{g.cfg.kinds[0]}")  # then one column per kind
    self.push_interval = max(1, round(self.pushes.interval_s / io.policy_dt))
    free = [int(k in self.style.free_kinds) for k in g.cfg.kinds]
    self.kind_free = wp.array(np.array(free, np.int32), dtype=int)
    spans = [self.layout[t] for t in STYLE_TERMS if t in self.layout.slices()]
    self.style_columns = wp.array(np.array([i for sl in spans for i in range(sl.start, sl.stop)], np.int32), dtype=int)
    self.scan_points = wp.array(self.scan_xy, dtype=wp.vec2)
    self.noise_scale = wp.array(self.noise_scale_np, dtype=float)
    if self.observation.privileged:
      self.privileged_offsets = self.critic_layout.offsets(priv_k.PrivilegedOffsets, partial=True)
      self.feet_privileged_offsets = self.critic_layout.offsets(priv_k.FeetPrivilegedOffsets, partial=True)
      pool = io.d.naconmax
      self.contact_ids = wp.array(np.arange(pool, dtype=np.int32), dtype=int)
      self.contact_force = wp.zeros(pool, dtype=wp.spatial_vector)  # every pool contact's, world frame
      self.foot_force = wp.zeros((n, self.nfeet), dtype=wp.vec3)
      self.ground_geom = int(np.flatnonzero(io.mjm.geom_bodyid == 0)[0])  # a tile: its friction is the world's
    self.rerandomize(io, io.seed)

  def rerandomize(self, io: TaskBuffers, seed: int) -> dict:
    """New per-world parameters, written in place (the captured step stays valid): see randomize()."""
    base = io.mjm.body(self.description.base_body).id
    with io.scoped():
      self.parameters = randomize(self.randomization, io.mjm, io.m, io.d, base, seed)
    return self.parameters

  def evaluate(self, io: TaskBuffers) -> None:
    super().evaluate(io)
    if self.style.free_kinds:  # after the constraints, before CaT reads them
      wp.launch(
        curriculum_k.free_kind_constraints_kernel,
        (io.nworld, self.style_columns.shape[0]),
        inputs=[self.world_kind, self.kind_free, self.style_columns, io.c],
      )
    wp.launch(
      curriculum_k.walk_clock_kernel,
      io.nworld,
      inputs=[
        self.level_col, self.share_col, self.kind_col, self.grid.nrow, self.grid.ncol, self.world_kind,
        self.kind_weight, self.level, self.walk_steps, io.metrics,
      ],
    )  # fmt: skip
    p = self.pushes
    wp.launch(
      push_k.push_kernel,
      io.nworld,
      inputs=[
        push_k.MODES.index(p.mode), self.push_interval, p.strength, io.seed, self.push_col, io.step_counter,
        io.episode_step, io.d.qvel, io.metrics,
      ],
    )  # fmt: skip

  def observe(self, io: TaskBuffers, only_reset: bool) -> None:
    """The actor's inputs into critic_obs[:, :nobs] (noise-free), the privileged columns after them,
    then obs = those inputs plus noise (obs is critic_obs itself when neither is asked for)."""
    o, n, k = self.observation, io.nworld, int(only_reset)
    clean = io.critic_obs
    self.write_observation(io, only_reset, clean)
    if o.privileged:
      d = io.d
      wp.launch(
        priv_k.privileged_kernel,
        n,
        inputs=[self.ground, self.scan_points, k, d.qpos, d.qvel, io.done, self.privileged_offsets, clean],
      )
      if not only_reset:  # the solver's forces of this step; a world reset since has none yet (the kernel writes 0)
        mjw.contact_force(io.m, d, self.contact_ids, True, self.contact_force)
        self.foot_force.zero_()
        wp.launch(
          priv_k.foot_force_kernel,
          d.naconmax,
          inputs=[self.geom_foot, self.geom_ground, d.nacon, d.contact.geom, d.contact.worldid, self.contact_force,
                  self.foot_force],
        )  # fmt: skip
      wp.launch(
        priv_k.feet_privileged_kernel,
        n,
        inputs=[self.ground, self.ground_geom, io.m.geom_friction, k, d.qpos, io.done, self.foot_force, self.feet,
                self.feet_privileged_offsets, clean],
      )  # fmt: skip
    if clean is not io.obs:
      wp.launch(
        priv_k.obs_noise_kernel,
        (n, self.num_obs),
        inputs=[io.seed, k, self.noise_scale, int(o.critic_noise), io.step_counter, io.done, clean, io.obs],
      )

  def reset(self, io: TaskBuffers, mask: wp.array) -> None:
    c, g = self.curriculum, self.grid
    wp.launch(
      curriculum_k.terrain_curriculum_kernel,
      io.nworld,
      inputs=[
        io.seed, g.nrow, g.ncol, g.cfg.tile_size, g.cfg.platform, io.policy_dt, c.promote_fraction, c.demote_fraction,
        self.frozen, self.tile_centre, self.world_kind, io.d.qpos, self.command, io.step_counter, mask, self.walk_steps, self.level,
        self.spawn_origin,
      ],
    )  # fmt: skip
    super().reset(io, mask)  # the robot on its new spawn origin, at the keyframe height above the tile

  def set_tiles(self, io: TaskBuffers, levels: np.ndarray | None, kinds: np.ndarray | None = None) -> None:
    """Hold world i on tile (levels[i], kinds[i]) (nworld,) from the next reset on, the curriculum
    off (the evaluation suite's tiles); None gives the worlds back to the curriculum. `kinds` are
    column indices of TerrainConfig.kinds (None keeps each world's)."""
    if levels is None:
      self.frozen.zero_()
      return
    g = self.grid
    levels = np.asarray(levels, np.int32)
    if levels.shape != (io.nworld,) or levels.min() < 0 or levels.max() >= g.nrow:
      raise ValueError(f"set_tiles: levels must be ({io.nworld},) in [0, {g.nrow})")
    self.level.assign(levels)
    if kinds is not None:
      kinds = np.asarray(kinds, np.int32)
      if kinds.shape != (io.nworld,) or kinds.min() < 0 or kinds.max() >= g.ncol:
        raise ValueError(f"set_tiles: kinds must be ({io.nworld},) in [0, {g.ncol})")
      self.assign_kinds(kinds)
    self.frozen.fill_(1)

  def assign_kinds(self, kinds: np.ndarray) -> None:
    """World i on kind column kinds[i] (nworld,) int32; kind_weight[k] = nworld / (worlds of kind
    k), 0 for a kind with none, so that the mean of metric terrain_level_<kind> over all worlds is
    that kind's mean level."""
    count = np.bincount(kinds, minlength=self.grid.ncol)
    self.world_kind.assign(kinds)
    self.kind_weight.assign(np.where(count > 0, len(kinds) / np.maximum(count, 1), 0.0).astype(np.float32))

  def curriculum_state(self, io: TaskBuffers) -> dict[str, np.ndarray]:
    """{"level", "kind"}: each world's terrain level and kind column (nworld,) int32, and
    "kind_names" (ncol,) str: what each column is."""
    return {
      "level": self.level.numpy().copy(),
      "kind": self.world_kind.numpy().copy(),
      "kind_names": np.array(self.grid.cfg.kinds),
    }

  def restore_curriculum_state(self, io: TaskBuffers, state: dict[str, np.ndarray]) -> str:
    """The saved levels, world for world where the worlds and their kinds are the same; otherwise
    each world draws its level from the saved worlds of its kind, matched by name (levels past
    this grid's last clipped to it). A kind that no saved world had keeps its fresh levels."""
    level = np.asarray(state["level"], np.int32)
    names = list(self.grid.cfg.kinds)
    saved = [str(k) for k in state.get("kind_names", names)]  # this grid's columns by name (-1: none)
    kind = np.array([names.index(k) if k in names else -1 for k in saved], np.int32)[
      np.asarray(state["kind"], np.int32)
    ]
    mine = self.world_kind.numpy()
    if level.shape == mine.shape and np.array_equal(kind, mine):
      new, how = level.copy(), "world for world"
    else:
      rng = np.random.default_rng(io.seed)
      new = self.level.numpy().copy()
      for k in np.unique(mine):
        pool = level[kind == k]
        if pool.size:
          new[mine == k] = rng.choice(pool, size=int((mine == k).sum()))
      how = f"drawn per kind from the checkpoint's {level.size} worlds"
    new = np.minimum(new, self.grid.nrow - 1).astype(np.int32)
    self.level.assign(new)
    return f"terrain levels restored {how} (mean {float(new.mean()):.2f})"

  def suite_worlds(self, cfg) -> int:
    from catwarp import suite

    return suite.terrain_suite_worlds(cfg, self.grid.ncol, self.grid.nrow)

  def run_suite(self, env, policy, cfg) -> dict:
    from catwarp import suite

    return suite.run_terrain_suite(env, policy, cfg)

  def level_counts(self) -> np.ndarray:
    """(nrow,) worlds per terrain level now (host; synchronises)."""
    return np.bincount(self.level.numpy(), minlength=self.grid.nrow)
