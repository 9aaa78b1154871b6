"""Procedural terrain written on the device: a grid of square heightfield tiles, rows = difficulty
levels, columns = kinds, each tile its own MuJoCo heightfield (one per tile keeps float32 precise
near every tile's centre; one very large heightfield does not).

Every kind is one entry of KIND_TABLE (its name, its options, the heights it can take) and one
device function registered with `@height_of(name)`; the kind list, the generator's parameter struct,
catwarp.terrain.TerrainConfig's options, their validation, the grid's height range and the kernel's
dispatch all follow from the table. Each tile has a flat square `platform` at its centre, where
worlds spawn. A `Ranged` option `x` is the pair `x_lo` (level 0) and `x_hi` (the last level): the
value grows linearly with the level.

Heights are z (m) in the tile's frame, the tile's edge at z = 0. MuJoCo stores a heightfield as
values in [0, 1] on an (n, n) grid, vertex (r, c) at x = -L/2 + c L / (n - 1),
y = -L/2 + r L / (n - 1), value index r n + c, surface z = value x size[2] in the geom's frame; each
tile's geom sits at its own z_min, so value = (z - z_min) / (z_max - z_min), with (z_min, z_max) the
heights its kind can take at its level (TerrainGrid.tile_z). A heightfield as tall as its own
tile's relief, not the grid's tallest, lets MuJoCo-Warp's broadphase drop the body parts above that
relief before its (costly) heightfield narrowphase. Each tile has its own n (TerrainGrid.tile_nvert):
a kind with sharp edges (the stairs' risers) can take finer cells, and the tiles of the other kinds
keep their coarse cells, so the robots on them test no more triangles than before.

Random numbers come from an integer hash of (seed, tile, index): regenerating with another seed is
one launch of terrain_kernel, in place, with no recompilation and no new graph. tests/test_terrain.py
checks every kind against a numpy twin of these functions.
"""

import dataclasses
import math
from collections.abc import Callable

import warp as wp

wp.set_module_options({"enable_backward": False})  # forward only: no adjoint code to compile

SNAP = wp.constant(1.0e-4)
"""Added before each floor() of a step or square index: a vertex on a boundary lands on the far side
in float32 as in float64 (0.4 / 0.2 is 1.9999999 in float32)."""
SQRT2 = wp.constant(1.4142135)  # 2D Perlin noise lies in [-sqrt(2) / 2, sqrt(2) / 2]
TWO_PI = wp.constant(6.2831855)
# hash_u32's multipliers and uniform's seed offset, typed so that the generated C++ holds them as
# unsigned (an int literal above 2^31 would be narrowed to int32 first, with a compiler warning)
HASH_M1 = wp.constant(wp.uint32(0x7FEB352D))
HASH_M2 = wp.constant(wp.uint32(0x846CA68B))
GOLDEN_U32 = wp.constant(wp.uint32(0x9E3779B9))

# -- the table ----------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Param:
  """One option of a kind: --terrain.<name>, its default, its help line and its bounds (inclusive;
  `positive` asks for > lo instead)."""

  name: str
  default: float | int
  doc: str
  lo: float = 0.0
  hi: float = 5.0
  positive: bool = False

  def fields(self) -> tuple[tuple[str, float | int, str], ...]:
    """(option name, default, help) of the config fields it makes."""
    return ((self.name, self.default, self.doc),)

  def problems(self, cfg) -> list[tuple[str, str, float]]:
    """(option, what is wrong, value) for each of its fields that cfg sets out of bounds."""
    out = []
    for name, _, _ in self.fields():
      v = getattr(cfg, name)
      ok = (self.lo < v if self.positive else self.lo <= v) and v <= self.hi
      if not ok:
        rule = (
          f"must be > {self.lo:g}"
          if self.positive and self.hi == math.inf
          else f"must lie in [{self.lo:g}, {self.hi:g}]"
        )
        out.append((name, rule, v))
    return out


@dataclasses.dataclass(frozen=True)
class Ranged(Param):
  """A pair of options <name>_lo and <name>_hi (hi >= lo): the value at level 0 and at the last
  level (or, for a random size, the range it is drawn from)."""

  default_hi: float = 0.0
  levelled: bool = True  # False: a range values are drawn from, the same at every level

  def fields(self):
    ends = (" At level 0.", " At the last level.") if self.levelled else (" Lower end.", " Upper end.")
    return (
      (f"{self.name}_lo", self.default, self.doc + ends[0]),
      (f"{self.name}_hi", self.default_hi, self.doc + ends[1]),
    )

  def problems(self, cfg):
    out = super().problems(cfg)
    lo, hi = getattr(cfg, f"{self.name}_lo"), getattr(cfg, f"{self.name}_hi")
    if not out and hi < lo:
      out.append((f"{self.name}_hi", f"must be >= --terrain.{self.name.replace('_', '-')}-lo", hi))
    return out


@dataclasses.dataclass(frozen=True)
class Kind:
  """A tile kind: its name (its id is its index in KIND_TABLE), its options, the range of heights
  its tiles take as (lowest, highest) of a config, and whether its heights are zeroed on the
  platform (kinds whose surface would otherwise cross it). `z_range` reads each levelled option's
  `_hi` end; given a config whose `_hi` ends hold one level's values, it must bound the heights of
  that level's tiles for every seed (each tile's heightfield spans just that range)."""

  name: str
  doc: str
  params: tuple[Param, ...] = ()
  z_range: Callable[[object], tuple[float, float]] = lambda cfg: (0.0, 0.0)
  flat_platform: bool = False


def _steps(cfg) -> int:
  """Whole stair treads between a tile's edge and its platform."""
  return math.floor(max(0.5 * (cfg.tile_size - cfg.platform), 0.0) / cfg.stairs_width + 1e-9)


def _ramp(cfg) -> float:
  return max(0.5 * (cfg.tile_size - cfg.platform), 0.0)


STAIRS = (
  Param("stairs_width", 0.3, "Tread of a step, m.", positive=True, hi=math.inf),
  Ranged("stairs", 0.02, "Rise of a step, m.", default_hi=0.15),
)
KIND_TABLE: tuple[Kind, ...] = (
  Kind("flat", "z = 0"),
  Kind(
    "perlin",
    "2D gradient (Perlin) noise of lattice perlin_cell, |z| <= the amplitude",
    (
      Param("perlin_cell", 1.0, "Lattice spacing of the Perlin noise, m.", positive=True, hi=math.inf),
      Ranged("perlin", 0.01, "Perlin amplitude (|z| <= it), m.", default_hi=0.08),
    ),
    lambda c: (-c.perlin_hi, c.perlin_hi),
    flat_platform=True,
  ),
  Kind(
    "checker",
    "blocks of height h on the odd squares of a checker_cell checkerboard, 0 elsewhere",
    (
      Param("checker_cell", 0.5, "Side of a checkerboard square, m.", positive=True, hi=math.inf),
      Ranged("checker", 0.02, "Height of the checkerboard's raised squares, m.", default_hi=0.12),
    ),
    lambda c: (0.0, c.checker_hi),
    flat_platform=True,
  ),
  Kind(
    "blocks",
    "blocks_n square blocks of random side and height in [0, h], spread at random; the highest one covering a point sets its height",
    (
      Param("blocks_n", 40, "Random blocks per tile.", hi=1000),
      Ranged(
        "blocks_size", 0.3, "Side of a random block, m.", positive=True, hi=math.inf, default_hi=1.0, levelled=False
      ),
      Ranged(
        "blocks", 0.02, "Largest height of a random block, m (each block's is uniform below it).", default_hi=0.15
      ),
    ),
    lambda c: (0.0, c.blocks_hi),
    flat_platform=True,
  ),
  Kind(
    "stairs_down",
    "a stepped pyramid: steps of stairs_width rising by h from the tile's edge to the central platform (walked down from it)",
    STAIRS,
    lambda c: (0.0, _steps(c) * c.stairs_hi),
  ),
  Kind(
    "stairs_up",
    "the same pyramid inverted, a stepped pit (walked up from the platform)",
    STAIRS,
    lambda c: (-_steps(c) * c.stairs_hi, 0.0),
  ),
  Kind(
    "slope",
    "a pyramid of slope s (rise over run) from the edge to the platform",
    (Ranged("slope", 0.0, "Slope of the pyramid, rise over run.", default_hi=0.3),),
    lambda c: (0.0, _ramp(c) * c.slope_hi),
  ),
)
KINDS = tuple(k.name for k in KIND_TABLE)


def kind_params() -> tuple[Param, ...]:
  """Every kind's options once, in table order (kinds may share one: the two stairs)."""
  out: dict[str, Param] = {}
  for kind in KIND_TABLE:
    for p in kind.params:
      out.setdefault(p.name, p)
  return tuple(out.values())


def _params_struct():
  """TerrainParams: the grid's shared settings, then every kind's options by their config names."""
  ann = {"tile_size": float, "platform": float, "seed": int}
  for p in kind_params():
    for name, default, _ in p.fields():
      ann[name] = int if isinstance(default, int) else float
  cls = type(
    "TerrainParams", (), {"__annotations__": ann, "__module__": __name__, "__doc__": "The generator's settings."}
  )
  return wp.struct(cls)


TerrainParams = _params_struct()

HEIGHTS: dict[str, wp.Function] = {}


def height_of(kind: str):
  """Registers the decorated wp.func as the heights of `kind`: z (m) of the tile at (x, y) from its
  centre, called as f(p: TerrainParams, difficulty in [0, 1], tile index, x, y, edge, ramp), where
  edge is the distance to the tile's edge (max norm) and ramp the run from the edge to the platform."""
  if kind not in KINDS:
    raise KeyError(f"height_of: {kind!r} is not in KIND_TABLE")

  def register(fn):
    HEIGHTS[kind] = fn
    return fn

  return register


# -- random numbers --------------------------------------------------------------------------------------


@wp.func
def hash_u32(x: wp.uint32) -> wp.uint32:
  """A 32-bit integer hash (xorshift-multiply, full avalanche); wraps modulo 2^32."""
  x = x ^ (x >> wp.uint32(16))
  x = x * HASH_M1
  x = x ^ (x >> wp.uint32(15))
  x = x * HASH_M2
  x = x ^ (x >> wp.uint32(16))
  return x


@wp.func
def uniform(seed: int, tile: int, i: int, j: int) -> float:
  """A number in [0, 1) from (seed, tile, i, j): the hash chained over the four, top 24 bits."""
  h = hash_u32(wp.uint32(seed) + GOLDEN_U32)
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


# -- the kinds' heights ---------------------------------------------------------------------------------


@height_of("flat")
@wp.func
def flat_height(p: TerrainParams, difficulty: float, tile: int, x: float, y: float, edge: float, ramp: float) -> float:
  return 0.0


@height_of("perlin")
@wp.func
def perlin_height(
  p: TerrainParams, difficulty: float, tile: int, x: float, y: float, edge: float, ramp: float
) -> float:
  half = 0.5 * p.tile_size
  amp = level_value(p.perlin_lo, p.perlin_hi, difficulty)
  return amp * SQRT2 * perlin(p.seed, tile, (x + half) / p.perlin_cell, (y + half) / p.perlin_cell)


@height_of("checker")
@wp.func
def checker_height(
  p: TerrainParams, difficulty: float, tile: int, x: float, y: float, edge: float, ramp: float
) -> float:
  half = 0.5 * p.tile_size
  i = int(wp.floor((x + half) / p.checker_cell + SNAP))
  j = int(wp.floor((y + half) / p.checker_cell + SNAP))
  z = float(0.0)
  if (i + j) % 2 == 1:
    z = level_value(p.checker_lo, p.checker_hi, difficulty)
  return z


@height_of("blocks")
@wp.func
def blocks_height(
  p: TerrainParams, difficulty: float, tile: int, x: float, y: float, edge: float, ramp: float
) -> float:
  top = level_value(p.blocks_lo, p.blocks_hi, difficulty)
  z = float(0.0)
  for b in range(p.blocks_n):
    cx = (uniform(p.seed, tile, b, 0) - 0.5) * p.tile_size
    cy = (uniform(p.seed, tile, b, 1) - 0.5) * p.tile_size
    hs = 0.5 * level_value(p.blocks_size_lo, p.blocks_size_hi, uniform(p.seed, tile, b, 2))
    if wp.abs(x - cx) <= hs and wp.abs(y - cy) <= hs:
      z = wp.max(z, top * uniform(p.seed, tile, b, 3))
  return z


@height_of("stairs_down")
@wp.func
def stairs_down_height(
  p: TerrainParams, difficulty: float, tile: int, x: float, y: float, edge: float, ramp: float
) -> float:
  return wp.floor(wp.min(edge, ramp) / p.stairs_width + SNAP) * level_value(p.stairs_lo, p.stairs_hi, difficulty)


@height_of("stairs_up")
@wp.func
def stairs_up_height(
  p: TerrainParams, difficulty: float, tile: int, x: float, y: float, edge: float, ramp: float
) -> float:
  return -stairs_down_height(p, difficulty, tile, x, y, edge, ramp)


@height_of("slope")
@wp.func
def slope_height(p: TerrainParams, difficulty: float, tile: int, x: float, y: float, edge: float, ramp: float) -> float:
  return level_value(p.slope_lo, p.slope_hi, difficulty) * wp.min(edge, ramp)


_unregistered = set(KINDS) - set(HEIGHTS)
if _unregistered:
  raise ImportError(f"kernels/terrain.py: no @height_of function for {sorted(_unregistered)}")
_HEIGHT_FUNCS = tuple(HEIGHTS[k] for k in KINDS)  # in id order, for the dispatch below
_FLAT_PLATFORM = tuple(k.flat_platform for k in KIND_TABLE)

# -- the generator ------------------------------------------------------------------------------------------


@wp.func
def tile_height(p: TerrainParams, kind: int, difficulty: float, tile: int, x: float, y: float) -> float:
  """z (m) of a tile of kind id `kind` at `difficulty` in [0, 1], at (x, y) from its centre."""
  half = 0.5 * p.tile_size
  hp = 0.5 * p.platform
  on_platform = wp.abs(x) <= hp and wp.abs(y) <= hp
  edge = half - wp.max(wp.abs(x), wp.abs(y))  # distance to the tile's edge (max norm), >= 0 inside
  ramp = wp.max(half - hp, 0.0)  # the run from the edge to the platform
  z = float(0.0)
  for i in range(wp.static(len(_HEIGHT_FUNCS))):  # unrolled: one branch per kind of the table
    if kind == i:
      if not (wp.static(_FLAT_PLATFORM[i]) and on_platform):
        z = wp.static(_HEIGHT_FUNCS[i])(p, difficulty, tile, x, y, edge, ramp)
  return z


@wp.kernel
def terrain_kernel(
  # In:
  params: TerrainParams,
  tile_kind_in: wp.array(dtype=int),
  tile_difficulty_in: wp.array(dtype=float),
  tile_adr_in: wp.array(dtype=int),
  tile_z_in: wp.array(dtype=wp.vec2),
  tile_nvert_in: wp.array(dtype=int),
  # Out:
  hfield_data_out: wp.array(dtype=float),
):
  """Launched over (ntile, nmax, nmax), nmax the largest of `tile_nvert_in`: every vertex of every
  tile's (n, n) heightfield, n = tile_nvert_in[tile], as MuJoCo's values in [0, 1] of the tile's
  (z_min, z_max) `tile_z_in` (heights beyond it are clamped); the threads past a tile's n do nothing."""
  tile, r, c = wp.tid()
  n = tile_nvert_in[tile]
  if r >= n or c >= n:
    return
  d = params.tile_size / float(n - 1)
  x = float(c) * d - 0.5 * params.tile_size
  y = float(r) * d - 0.5 * params.tile_size
  z = tile_height(params, tile_kind_in[tile], tile_difficulty_in[tile], tile, x, y)
  zr = tile_z_in[tile]
  v = (z - zr[0]) / (zr[1] - zr[0])
  hfield_data_out[tile_adr_in[tile] + r * n + c] = wp.clamp(v, 0.0, 1.0)
