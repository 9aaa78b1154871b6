"""The terrain curriculum (paper Sec. V-A, after Rudin et al.): at each reset a world whose episode
walked far enough moves up a level, one that covered less than half its commanded distance moves
down; the world then spawns on the platform of its (level, kind) tile. Kinds stay with the world."""

import warp as wp

wp.set_module_options({"enable_backward": False})  # forward only: no adjoint code to compile


@wp.kernel
def terrain_curriculum_kernel(
  # Model:
  seed: int,
  nrow: int,
  ncol: int,
  tile_size: float,
  platform: float,
  policy_dt: float,
  promote_fraction: float,
  demote_fraction: float,
  frozen_in: wp.array(dtype=int),
  tile_centre: wp.array(dtype=wp.vec2),
  world_kind: wp.array(dtype=int),
  # Data in:
  qpos_in: wp.array2d(dtype=float),
  command_in: wp.array2d(dtype=float),
  step_counter_in: wp.array(dtype=int),
  mask_in: wp.array(dtype=int),
  # In/out:
  walk_steps_inout: wp.array(dtype=int),
  level_inout: wp.array(dtype=int),
  spawn_origin_inout: wp.array(dtype=wp.vec2),
):
  """For each masked world (nworld,): unless frozen_in[0] (evaluation: each world keeps its tile; a
  device flag, so that a captured step sees it change), if its
  episode ran (walk_steps > 0), the base's distance from
  its spawn origin moves its level: up past promote_fraction x tile_size (from the last level, to a
  random one, so that solved worlds keep sampling every level), down below demote_fraction x its
  commanded distance |v^des_xy| x time (never below 0). Then walk_steps = 0 and a new spawn origin
  on the (level, kind) tile's platform, uniform within 0.4 x platform of its centre."""
  w = wp.tid()
  if mask_in[w] == 0:
    return
  rng = wp.rand_init(seed + 104729 * step_counter_in[0], 2 * w + 1)
  steps = walk_steps_inout[w]
  level = level_inout[w]
  if steps > 0 and frozen_in[0] == 0:
    o = spawn_origin_inout[w]
    dist = wp.length(wp.vec2(qpos_in[w, 0] - o[0], qpos_in[w, 1] - o[1]))
    wanted = wp.length(wp.vec2(command_in[w, 0], command_in[w, 1])) * float(steps) * policy_dt
    if dist > promote_fraction * tile_size:
      level = level + 1
      if level >= nrow:
        level = wp.min(int(wp.randf(rng) * float(nrow)), nrow - 1)
    elif dist < demote_fraction * wanted:
      level = wp.max(level - 1, 0)
  level_inout[w] = level
  walk_steps_inout[w] = 0
  c = tile_centre[level * ncol + world_kind[w]]
  r = 0.4 * platform
  spawn_origin_inout[w] = wp.vec2(c[0] + r * (2.0 * wp.randf(rng) - 1.0), c[1] + r * (2.0 * wp.randf(rng) - 1.0))


@wp.kernel
def walk_clock_kernel(
  # Model:
  metric_col: int,
  share_col: int,
  kind_col: int,
  nrow: int,
  ncol: int,
  world_kind: wp.array(dtype=int),
  kind_weight: wp.array(dtype=float),
  # In:
  level_in: wp.array(dtype=int),
  # In/out:
  walk_steps_inout: wp.array(dtype=int),
  # Out:
  metrics_out: wp.array2d(dtype=float),
):
  """Every policy step (nworld,): one more step walked on this tile; the world's level as the
  metric at metric_col, as a one-hot over the levels at share_col..share_col+nrow-1 (their means
  are the share of worlds on each level), and at kind_col + its kind, level x kind_weight[kind]
  (nworld over the worlds of that kind; 0 in the other kinds' columns): the mean of column
  kind_col + k over all worlds is then the mean level of kind k's worlds."""
  w = wp.tid()
  walk_steps_inout[w] = walk_steps_inout[w] + 1
  level = level_in[w]
  metrics_out[w, metric_col] = float(level)
  for k in range(nrow):
    metrics_out[w, share_col + k] = float(int(k == level))
  kind = world_kind[w]
  for k in range(ncol):
    metrics_out[w, kind_col + k] = float(int(k == kind)) * float(level) * kind_weight[k]


@wp.kernel
def free_kind_constraints_kernel(
  # Model:
  world_kind: wp.array(dtype=int),
  kind_free: wp.array(dtype=int),
  columns: wp.array(dtype=int),
  # In/out:
  c_inout: wp.array2d(dtype=float),
):
  """For each (world, listed constraint column) (nworld, ncolumns): on a tile kind whose kind_free
  entry is 1, the constraint holds, c = min(c, 0): no CaT termination from it there, and no
  violation counted (the style constraints off the kinds they are kept to, --style.free-kinds)."""
  w, j = wp.tid()
  if kind_free[world_kind[w]] != 0:
    k = columns[j]
    c_inout[w, k] = wp.min(c_inout[w, k], 0.0)
