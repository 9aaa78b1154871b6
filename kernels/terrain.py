"""Procedural terrain written on the device: a grid of square heightfield tiles, rows = difficulty
levels, columns = kinds, each tile its own MuJoCo heightfield (one per tile keeps float32 precise
near every tile's centre; one very large heightfield does not).

Kinds (KIND_*), all with a flat square `platform` at the tile's centre, where worlds spawn:
  flat          z = 0
  perlin        2D gradient (Perlin) noise of lattice `perlin_cell`, |z| <= amplitude
  checker       blocks of height h on the odd squares of a `checker_cell` checkerboard, 0 elsewhere
  blocks        `blocks_n` square blocks of random side and height in [0, h], spread at random; the
                highest one covering a point sets its height
  stairs_down   a stepped pyramid: steps of `stairs_width` rising by h from the tile's edge to the
                central platform (a robot on the platform walks down)
  stairs_up     the same pyramid inverted, a stepped pit (a robot on the platform walks up)
  slope         a pyramid of slope s (rise over run) from the edge to the platform
where h, the amplitude and s grow linearly from their `*_lo` (level 0) to `*_hi` (the last level).

Heights are z (m) in the tile's frame, the tile's edge at z = 0. MuJoCo stores a heightfield as
values in [0, 1] on an (nvert, nvert) grid, vertex (r, c) at x = -L/2 + c L / (nvert - 1),
y = -L/2 + r L / (nvert - 1), value index r nvert + c, surface z = value x size[2] in the geom's
frame; the tile's geom sits at z = z_min, so value = (z - z_min) / (z_max - z_min).

Random numbers come from an integer hash of (seed, tile, index): regenerating with another seed is
one launch of terrain_kernel, in place, with no recompilation and no new graph. tests/test_terrain.py
checks every kind against a numpy twin of these functions.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})  # forward only: no adjoint code to compile

KINDS = ("flat", "perlin", "checker", "blocks", "stairs_down", "stairs_up", "slope")
KIND_FLAT = wp.constant(0)
KIND_PERLIN = wp.constant(1)
KIND_CHECKER = wp.constant(2)
KIND_BLOCKS = wp.constant(3)
KIND_STAIRS_DOWN = wp.constant(4)
KIND_STAIRS_UP = wp.constant(5)
KIND_SLOPE = wp.constant(6)
SNAP = wp.constant(1.0e-4)
"""Added before each floor() of a step or square index: a vertex on a boundary lands on the far side
in float32 as in float64 (0.4 / 0.2 is 1.9999999 in float32)."""
SQRT2 = wp.constant(1.4142135)  # 2D Perlin noise lies in [-sqrt(2) / 2, sqrt(2) / 2]
TWO_PI = wp.constant(6.2831855)


@wp.struct
class TerrainParams:
  """Every setting of the generator (catwarp.terrain.TerrainConfig documents each one)."""

  tile_size: float
  nvert: int
  platform: float
  z_min: float
  z_max: float
  seed: int
  perlin_cell: float
  perlin_lo: float
  perlin_hi: float
  checker_cell: float
  checker_lo: float
  checker_hi: float
  blocks_n: int
  blocks_size_lo: float
  blocks_size_hi: float
  blocks_lo: float
  blocks_hi: float
  stairs_width: float
  stairs_lo: float
  stairs_hi: float
  slope_lo: float
  slope_hi: float


@wp.func
def hash_u32(x: wp.uint32) -> wp.uint32:
  """A 32-bit integer hash (xorshift-multiply, full avalanche); wraps modulo 2^32."""
  x = x ^ (x >> wp.uint32(16))
  x = x * wp.uint32(0x7FEB352D)
  x = x ^ (x >> wp.uint32(15))
  x = x * wp.uint32(0x846CA68B)
  x = x ^ (x >> wp.uint32(16))
  return x


@wp.func
def uniform(seed: int, tile: int, i: int, j: int) -> float:
  """A number in [0, 1) from (seed, tile, i, j): the hash chained over the four, top 24 bits."""
  h = hash_u32(wp.uint32(seed) + wp.uint32(0x9E3779B9))
  h = hash_u32(h ^ wp.uint32(tile))
  h = hash_u32(h ^ wp.uint32(i))
  h = hash_u32(h ^ wp.uint32(j))
  return float(h >> wp.uint32(8)) * (1.0 / 16777216.0)


@wp.func
def fade(t: float) -> float:
  return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


@wp.func
def corner_dot(seed: int, tile: int, ix: int, iy: int, dx: float, dy: float) -> float:
  a = TWO_PI * uniform(seed, tile, ix, iy)
  return wp.cos(a) * dx + wp.sin(a) * dy


@wp.func
def perlin(seed: int, tile: int, u: float, v: float) -> float:
  """2D gradient noise at lattice coordinates (u, v) >= 0, in [-sqrt(2) / 2, sqrt(2) / 2]."""
  ix = int(wp.floor(u))
  iy = int(wp.floor(v))
  fx = u - float(ix)
  fy = v - float(iy)
  n00 = corner_dot(seed, tile, ix, iy, fx, fy)
  n10 = corner_dot(seed, tile, ix + 1, iy, fx - 1.0, fy)
  n01 = corner_dot(seed, tile, ix, iy + 1, fx, fy - 1.0)
  n11 = corner_dot(seed, tile, ix + 1, iy + 1, fx - 1.0, fy - 1.0)
  sx = fade(fx)
  sy = fade(fy)
  return wp.lerp(wp.lerp(n00, n10, sx), wp.lerp(n01, n11, sx), sy)


@wp.func
def level_value(lo: float, hi: float, difficulty: float) -> float:
  return lo + (hi - lo) * difficulty


@wp.func
def tile_height(p: TerrainParams, kind: int, difficulty: float, tile: int, x: float, y: float) -> float:
  """z (m) of a tile of `kind` at `difficulty` in [0, 1], at (x, y) from its centre."""
  half = 0.5 * p.tile_size
  hp = 0.5 * p.platform
  on_platform = wp.abs(x) <= hp and wp.abs(y) <= hp
  edge = half - wp.max(wp.abs(x), wp.abs(y))  # distance to the tile's edge (max norm), >= 0 inside
  ramp = wp.max(half - hp, 0.0)  # the run from the edge to the platform
  z = float(0.0)
  if kind == KIND_PERLIN:
    if not on_platform:
      amp = level_value(p.perlin_lo, p.perlin_hi, difficulty)
      z = amp * SQRT2 * perlin(p.seed, tile, (x + half) / p.perlin_cell, (y + half) / p.perlin_cell)
  elif kind == KIND_CHECKER:
    if not on_platform:
      i = int(wp.floor((x + half) / p.checker_cell + SNAP))
      j = int(wp.floor((y + half) / p.checker_cell + SNAP))
      if (i + j) % 2 == 1:
        z = level_value(p.checker_lo, p.checker_hi, difficulty)
  elif kind == KIND_BLOCKS:
    if not on_platform:
      top = level_value(p.blocks_lo, p.blocks_hi, difficulty)
      for b in range(p.blocks_n):
        cx = (uniform(p.seed, tile, b, 0) - 0.5) * p.tile_size
        cy = (uniform(p.seed, tile, b, 1) - 0.5) * p.tile_size
        hs = 0.5 * level_value(p.blocks_size_lo, p.blocks_size_hi, uniform(p.seed, tile, b, 2))
        if wp.abs(x - cx) <= hs and wp.abs(y - cy) <= hs:
          z = wp.max(z, top * uniform(p.seed, tile, b, 3))
  elif kind == KIND_STAIRS_DOWN or kind == KIND_STAIRS_UP:
    step = level_value(p.stairs_lo, p.stairs_hi, difficulty)
    k = wp.floor(wp.min(edge, ramp) / p.stairs_width + SNAP)
    z = k * step
    if kind == KIND_STAIRS_UP:
      z = -z
  elif kind == KIND_SLOPE:
    z = level_value(p.slope_lo, p.slope_hi, difficulty) * wp.min(edge, ramp)
  return z


@wp.func
def grid_spacing(params: TerrainParams) -> float:
  """The distance between neighbouring vertices of a tile's grid, m."""
  return params.tile_size / float(params.nvert - 1)


@wp.kernel
def terrain_kernel(
  # In:
  params: TerrainParams,
  tile_kind_in: wp.array(dtype=int),
  tile_difficulty_in: wp.array(dtype=float),
  tile_adr_in: wp.array(dtype=int),
  # Out:
  hfield_data_out: wp.array(dtype=float),
):
  """Launched over (ntile, nvert, nvert): every vertex of every tile's heightfield, as MuJoCo's
  values in [0, 1] (heights beyond [z_min, z_max] are clamped)."""
  tile, r, c = wp.tid()
  d = grid_spacing(params)
  x = float(c) * d - 0.5 * params.tile_size
  y = float(r) * d - 0.5 * params.tile_size
  z = tile_height(params, tile_kind_in[tile], tile_difficulty_in[tile], tile, x, y)
  v = (z - params.z_min) / (params.z_max - params.z_min)
  hfield_data_out[tile_adr_in[tile] + r * params.nvert + c] = wp.clamp(v, 0.0, 1.0)
