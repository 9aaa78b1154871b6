"""The ground's height as a query: every kernel that measures a height above the ground (foot
clearance and swing apex, base height, the fall test, the spawn height) asks `ground_height`.

Two grounds: FLAT, a plane at z = `Ground.height`; TILES, the grid of heightfield tiles that
kernels/terrain.py writes (tile (row, col) = index row ncol + col, its lower-left corner at
origin + (col, row) tile_size), bilinear between its vertices, and `height` outside the grid.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})  # forward only: no adjoint code to compile

FLAT = wp.constant(0)
TILES = wp.constant(1)


@wp.struct
class Ground:
  kind: int
  """FLAT or TILES."""
  height: float
  """Height of the flat ground (TILES: of the ground around the grid), m."""
  data: wp.array(dtype=float)
  """TILES: the model's hfield_data, MuJoCo's values in [0, 1]."""
  tile_adr: wp.array(dtype=int)
  """TILES: (ntile,) where each tile's values start in `data` (its hfield_adr)."""
  tile_nvert: wp.array(dtype=int)
  """TILES: (ntile,) vertices per side of each tile's heightfield."""
  tile_size: float
  """TILES: side of a tile, m."""
  nrow: int
  """TILES: rows of tiles (along y)."""
  ncol: int
  """TILES: columns of tiles (along x)."""
  origin: wp.vec2
  """TILES: the grid's lower-left corner (x, y), m."""
  tile_z: wp.array(dtype=wp.vec2)
  """TILES: (ntile,) each tile's heights of value 0 and value 1, m."""


def flat_ground(height: float = 0.0) -> Ground:
  g = Ground()
  g.kind = FLAT
  g.height = height
  return g


@wp.func
def tiles_height(g: Ground, x: float, y: float) -> float:
  u = (x - g.origin[0]) / g.tile_size
  v = (y - g.origin[1]) / g.tile_size
  if u < 0.0 or v < 0.0 or u >= float(g.ncol) or v >= float(g.nrow):
    return g.height
  col = int(wp.floor(u))
  row = int(wp.floor(v))
  tile = row * g.ncol + col
  n = g.tile_nvert[tile]
  m = n - 1
  lx = (u - float(col)) * float(m)
  ly = (v - float(row)) * float(m)
  c = wp.min(int(wp.floor(lx)), m - 1)
  r = wp.min(int(wp.floor(ly)), m - 1)
  fx = lx - float(c)
  fy = ly - float(r)
  a = g.tile_adr[tile] + r * n + c
  lo = wp.lerp(g.data[a], g.data[a + 1], fx)
  hi = wp.lerp(g.data[a + n], g.data[a + n + 1], fx)
  zr = g.tile_z[tile]
  return zr[0] + (zr[1] - zr[0]) * wp.lerp(lo, hi, fy)


@wp.func
def ground_height(ground: Ground, x: float, y: float) -> float:
  """Height (m) of the ground below the point (x, y)."""
  if ground.kind == TILES:
    return tiles_height(ground, x, y)
  return ground.height


@wp.kernel
def ground_height_kernel(
  # In:
  ground: Ground,
  xy_in: wp.array(dtype=wp.vec2),
  # Out:
  height_out: wp.array(dtype=float),
):
  """height_out[i] = ground_height at xy_in[i]: the query on its own, for hosts and tests."""
  i = wp.tid()
  height_out[i] = ground_height(ground, xy_in[i][0], xy_in[i][1])
