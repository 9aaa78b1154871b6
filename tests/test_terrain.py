"""The terrain kernels against a numpy twin, on Warp's CPU device: heights of every kind at known
points, the Perlin range, the block layout, step heights, each tile's height range (and the
broadphase pairs it spares), MuJoCo's reading of the heightfields (mj_ray from above), the bilinear
ground query and regeneration in place."""

import dataclasses

import mujoco
import numpy as np
import pytest
import warp as wp

from catwarp.kernels import ground as ground_k
from catwarp.kernels import terrain as terrain_k
from catwarp.terrain import TerrainConfig, TerrainGrid
from tests.helpers import SMALL

# regeneration is also tested on CUDA (the GPU machine's tests phase runs this file)
CUDA = pytest.param("cuda:0", marks=pytest.mark.skipif(not wp.is_cuda_available(), reason="needs a CUDA device"))


# -- the numpy twin of kernels/terrain.py ---------------------------------------------------------------

M32 = np.uint64(0xFFFFFFFF)


def np_hash(x):
  x = np.asarray(x, np.uint64) & M32
  x ^= x >> np.uint64(16)
  x = (x * np.uint64(0x7FEB352D)) & M32
  x ^= x >> np.uint64(15)
  x = (x * np.uint64(0x846CA68B)) & M32
  x ^= x >> np.uint64(16)
  return x


def np_uniform(seed, tile, i, j):
  h = np_hash((np.uint64(seed) + np.uint64(0x9E3779B9)) & M32)
  for v in (tile, i, j):
    h = np_hash(h ^ (np.asarray(v, np.int64).astype(np.uint64) & M32))
  return (h >> np.uint64(8)).astype(np.float64) / 16777216.0


def np_perlin(seed, tile, u, v):
  ix, iy = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
  fx, fy = u - ix, v - iy

  def dot(cx, cy, dx, dy):
    a = 2 * np.pi * np_uniform(seed, tile, cx, cy)
    return np.cos(a) * dx + np.sin(a) * dy

  fade = lambda t: t**3 * (t * (t * 6 - 15) + 10)  # noqa: E731
  n00, n10 = dot(ix, iy, fx, fy), dot(ix + 1, iy, fx - 1, fy)
  n01, n11 = dot(ix, iy + 1, fx, fy - 1), dot(ix + 1, iy + 1, fx - 1, fy - 1)
  sx, sy = fade(fx), fade(fy)
  lo, hi = n00 + (n10 - n00) * sx, n01 + (n11 - n01) * sx
  return lo + (hi - lo) * sy


def _lv(c, name, d):
  return getattr(c, f"{name}_lo") + (getattr(c, f"{name}_hi") - getattr(c, f"{name}_lo")) * d


def np_perlin_height(c, d, tile, x, y, seed, run):
  half = c.tile_size / 2
  return (
    _lv(c, "perlin", d) * np.sqrt(2) * np_perlin(seed, tile, (x + half) / c.perlin_cell, (y + half) / c.perlin_cell)
  )


def np_checker_height(c, d, tile, x, y, seed, run):
  half = c.tile_size / 2
  odd = (np.floor((x + half) / c.checker_cell + 1e-4) + np.floor((y + half) / c.checker_cell + 1e-4)) % 2 == 1
  return np.where(odd, _lv(c, "checker", d), 0.0)


def np_blocks_height(c, d, tile, x, y, seed, run):
  z = np.zeros_like(x)
  for b in range(c.blocks_n):
    cx, cy = (np_uniform(seed, tile, b, 0) - 0.5) * c.tile_size, (np_uniform(seed, tile, b, 1) - 0.5) * c.tile_size
    hs = 0.5 * (c.blocks_size_lo + (c.blocks_size_hi - c.blocks_size_lo) * np_uniform(seed, tile, b, 2))
    inside = (np.abs(x - cx) <= hs) & (np.abs(y - cy) <= hs)
    z = np.where(inside, np.maximum(z, _lv(c, "blocks", d) * np_uniform(seed, tile, b, 3)), z)
  return z


NP_HEIGHTS = {  # kind -> its twin (c, difficulty, tile, x, y, seed, run from the edge, capped at the ramp)
  "flat": lambda c, d, tile, x, y, seed, run: np.zeros_like(x),
  "perlin": np_perlin_height,
  "checker": np_checker_height,
  "blocks": np_blocks_height,
  "stairs_down": lambda c, d, tile, x, y, seed, run: np.floor(run / c.stairs_width + 1e-4) * _lv(c, "stairs", d),
  "stairs_up": lambda c, d, tile, x, y, seed, run: -np.floor(run / c.stairs_width + 1e-4) * _lv(c, "stairs", d),
  "slope": lambda c, d, tile, x, y, seed, run: _lv(c, "slope", d) * run,
}


def np_tile_height(c: TerrainConfig, kind: str, d: float, tile: int, x, y, seed=None):
  """The twin of tile_height: the kind's twin, zeroed on the platform for the table's flat_platform kinds."""
  seed = c.seed if seed is None else seed
  hp = c.platform / 2
  run = np.minimum(c.tile_size / 2 - np.maximum(np.abs(x), np.abs(y)), c.ramp)
  z = NP_HEIGHTS[kind](c, d, tile, x, y, seed, run)
  if terrain_k.KIND_TABLE[terrain_k.KINDS.index(kind)].flat_platform:
    z = np.where((np.abs(x) <= hp) & (np.abs(y) <= hp), 0.0, z)
  return z


GRIDS = pytest.mark.parametrize(
  "cells", [{}, {"fine_kinds": ("checker", "stairs_down"), "fine_resolution": 0.05}], ids=["uniform", "fine"]
)
"""The grid of a test whole at --terrain.resolution, and with two kinds at finer cells."""


def test_the_table_gives_every_kind_a_height_function_and_a_twin():
  assert set(terrain_k.HEIGHTS) == set(terrain_k.KINDS) == set(NP_HEIGHTS)
  # the generator's struct and the config have every kind's options, by the same names
  names = [n for p in terrain_k.kind_params() for n, _, _ in p.fields()]
  assert set(names) <= set(terrain_k.TerrainParams.vars)
  assert set(names) <= {f.name for f in dataclasses.fields(TerrainConfig)}
  assert len(names) == len(set(names))  # the two stairs share theirs: each option once
  with pytest.raises(KeyError, match="lava"):
    terrain_k.height_of("lava")


def test_the_height_range_follows_the_kinds_in_use():
  cfg = TerrainConfig(**{**SMALL, "kinds": ("flat", "slope")})  # ramp 0.75 m, slope up to 0.3
  assert cfg.z_range() == pytest.approx((-0.01, 0.75 * cfg.slope_hi + 0.01))
  cfg = TerrainConfig(**{**SMALL, "kinds": ("stairs_up", "perlin")})  # 3 treads of 0.2 m in the 0.75 m ramp
  assert cfg.z_range() == pytest.approx((-3 * cfg.stairs_hi - 0.01, cfg.perlin_hi + 0.01))


def test_each_tile_spans_the_heights_of_its_kind_at_its_level_and_no_more():
  cfg = TerrainConfig(**SMALL)  # 3 levels: difficulty 0, 0.5, 1; 3 treads of 0.2 m in the 0.75 m ramp
  grid = TerrainGrid(cfg)
  at = lambda name, d: getattr(cfg, f"{name}_lo") + (getattr(cfg, f"{name}_hi") - getattr(cfg, f"{name}_lo")) * d  # noqa: E731
  want = {
    "flat": lambda d: (0.0, 0.0),
    "perlin": lambda d: (-at("perlin", d), at("perlin", d)),
    "checker": lambda d: (0.0, at("checker", d)),
    "blocks": lambda d: (0.0, at("blocks", d)),
    "stairs_down": lambda d: (0.0, 3 * at("stairs", d)),
    "stairs_up": lambda d: (-3 * at("stairs", d), 0.0),
    "slope": lambda d: (0.0, cfg.ramp * at("slope", d)),
  }
  assert set(want) == set(cfg.kinds)
  x, y = local_xy(grid)
  for t in range(grid.ntile):
    level, k = divmod(t, grid.ncol)
    kind, d = cfg.kinds[k], level / (cfg.levels - 1)
    lo, hi = want[kind](d)
    np.testing.assert_allclose(grid.tile_z[t], (lo - 0.01, hi + 0.01), atol=1e-6, err_msg=f"{kind} level {level}")
    for seed in range(4):  # whatever the seed, no height of the tile is clamped
      z = np_tile_height(cfg, kind, d, t, x, y, seed=seed)
      assert grid.tile_z[t, 0] <= z.min() and z.max() <= grid.tile_z[t, 1], (kind, level, seed)
  assert grid.tile_z[:, 0].min() >= grid.z_min - 1e-6 and grid.tile_z[:, 1].max() <= grid.z_max + 1e-6


def test_a_body_part_above_a_tiles_relief_is_not_paired_with_it():
  """MuJoCo-Warp's broadphase bounds a heightfield by its elevation size: a capsule 30 cm above a
  flat tile (or a low tile of blocks) is left out of the narrowphase, one 5 mm above is not, though
  the grid's stairs rise 45 cm."""
  import mujoco_warp as mjw

  cfg = TerrainConfig(**{**SMALL, "kinds": ("flat", "blocks", "stairs_down")})
  grid = TerrainGrid(cfg)
  spec = mujoco.MjSpec()
  grid.add_to_spec(spec)
  body = spec.worldbody.add_body(name="shin", pos=[0, 0, 1])
  body.add_freejoint()
  body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.04, 0.1, 0], quat=[0.7071068, 0, 0.7071068, 0],
                contype=0, conaffinity=1)  # fmt: skip
  mjm = spec.compile()
  grid.fill(mjm)
  centres = grid.tile_centres()
  pairs = {}
  for tile in (0, 1):  # level 0: flat (relief 0), blocks (at most blocks_lo = 2 cm; 0 on the platform)
    for gap in (0.3, 0.005):
      d = mujoco.MjData(mjm)
      d.qpos[:3] = [*centres[tile], 0.04 + gap]  # above the tile's centre, lying: its lowest point gap m up
      mujoco.mj_forward(mjm, d)
      m, dw = mjw.put_model(mjm), mjw.put_data(mjm, d, nconmax=16, njmax=64)
      mjw.collision(m, dw)
      pairs[tile, gap] = int(dw.ncollision.numpy()[0])
  assert pairs[0, 0.3] == pairs[1, 0.3] == 0, pairs
  assert pairs[0, 0.005] >= 1 and pairs[1, 0.005] >= 1, pairs


def test_a_fine_stairs_tile_makes_its_riser_a_shorter_ramp_in_mujoco_warp():
  """A 2 cm sphere 5 mm above the lower tread, 8 cm before the riser, is in the riser's ramp at
  0.1 m cells (the ramp spans the cell before the riser: 3 cm high there at a 15 cm rise) and
  touches nothing at 0.05 m cells, where the ramp starts 3 cm further on: MuJoCo-Warp's contacts on
  the stairs tile that --terrain.fine-kinds makes finer, beside a flat tile that stays coarse."""
  import mujoco_warp as mjw

  dists = {}
  for fine in ((), ("stairs_down",)):
    cfg = TerrainConfig(**{**SMALL, "kinds": ("flat", "stairs_down")}, fine_kinds=fine, fine_resolution=0.05)
    grid = TerrainGrid(cfg)
    spec = mujoco.MjSpec()
    grid.add_to_spec(spec)
    body = spec.worldbody.add_body(name="ball", pos=[0, 0, 1])
    body.add_freejoint()
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.02, 0, 0], contype=0, conaffinity=1)
    mjm = spec.compile()
    grid.fill(mjm)
    assert mjm.hfield_nrow[mjm.hfield("terrain_2_stairs_down").id] == (41 if fine else 21)
    assert mjm.hfield_nrow[mjm.hfield("terrain_2_flat").id] == 21
    x0, y0 = grid.tile_centres()[2 * grid.ncol + 1] - 0.5 * cfg.tile_size  # level 2: a 15 cm rise
    d = mujoco.MjData(mjm)
    d.qpos[:3] = [x0 + 0.12, y0 + 0.5 * cfg.tile_size, 0.025]  # 0.12 m from the edge, the riser at 0.2
    mujoco.mj_forward(mjm, d)
    m, dw = mjw.put_model(mjm), mjw.put_data(mjm, d, nconmax=16, njmax=64)
    mjw.collision(m, dw)
    dists[bool(fine)] = dw.contact.dist.numpy()[: int(dw.nacon.numpy()[0])]
  assert len(dists[False]) >= 1 and (dists[False] < -0.002).all(), dists  # in the ramp
  assert not (dists[True] < 0).any(), dists


def test_the_border_is_flat_ground_at_zero_of_the_tiles_geom_type():
  """Each of the four borders holds a sphere, a capsule and a box at z = 0 (MuJoCo-Warp's contacts,
  5 mm deep, normal up), and the world body has heightfields only: the robot's colliders meet no
  box, so MuJoCo-Warp pairs them with heightfields alone (no box-box convex narrowphase)."""
  import mujoco_warp as mjw
  from mujoco_warp._src.types import GeomType

  cfg = TerrainConfig(**{**SMALL, "kinds": ("flat", "stairs_down")})
  grid = TerrainGrid(cfg)
  spec = mujoco.MjSpec()
  grid.add_to_spec(spec)
  shapes = {
    "sphere": dict(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.05, 0, 0]),
    "capsule": dict(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.05, 0.1, 0], quat=[0.7071068, 0, 0.7071068, 0]),
    "box": dict(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, 0.08, 0.05]),
  }  # each 0.05 m from its centre down
  for name, geom in shapes.items():
    body = spec.worldbody.add_body(name=name, pos=[0, 0, 1])
    body.add_freejoint()
    body.add_geom(name=name, contype=0, conaffinity=1, **geom)
  mjm = spec.compile()
  grid.fill(mjm)
  world_types = {int(mjm.geom_type[g]) for g in range(mjm.ngeom) if mjm.geom_bodyid[g] == 0}
  assert world_types == {int(mujoco.mjtGeom.mjGEOM_HFIELD)}
  n = len(GeomType)
  counts = mjw.put_model(mjm).geom_pair_type_count
  paired = {
    (GeomType(i).name, GeomType(j).name)
    for i in range(n)
    for j in range(i, n)
    if counts[(i * (2 * n - i - 1)) // 2 + j]
  }
  assert paired == {("HFIELD", "SPHERE"), ("HFIELD", "CAPSULE"), ("HFIELD", "BOX")}, paired
  for side in ("xneg", "xpos", "yneg", "ypos"):
    x, y = mjm.geom(f"terrain_border_{side}").pos[:2]
    d = mujoco.MjData(mjm)
    for k, name in enumerate(shapes):  # 0.3 m apart along x, 5 mm into the ground
      d.qpos[mjm.joint(mjm.body(name).jntadr[0]).qposadr[0] :][:3] = [x - 0.3 + 0.3 * k, y, 0.045]
    mujoco.mj_forward(mjm, d)
    m, dw = mjw.put_model(mjm), mjw.put_data(mjm, d, nconmax=64, njmax=256)
    mjw.collision(m, dw)
    nacon = int(dw.nacon.numpy()[0])
    geoms = dw.contact.geom.numpy()[:nacon]
    dist, frame = dw.contact.dist.numpy()[:nacon], dw.contact.frame.numpy()[:nacon]
    for name in shapes:
      mine = (geoms == mjm.geom(name).id).any(1)
      assert mine.any(), (side, name)
      np.testing.assert_allclose(dist[mine], -0.005, atol=1e-3, err_msg=f"{side} {name}")
      np.testing.assert_allclose(frame[mine, 0], [[0, 0, 1]] * int(mine.sum()), atol=1e-4, err_msg=f"{side} {name}")


@GRIDS
def test_the_grid_reads_heights_as_mujoco_does(cells):
  cfg = TerrainConfig(**SMALL, **cells)
  grid, mjm = compiled(cfg)
  got, want = grid.heights(mjm.hfield_data), heights(grid, mjm.hfield_data, mjm)
  fine = set(cells.get("fine_kinds", ()))
  for t in range(grid.ntile):
    n = 41 if cfg.kinds[t % grid.ncol] in fine else 21  # 2 m tiles at 0.05 and 0.1 m
    assert got[t].shape == want[t].shape == (n, n), t
    np.testing.assert_allclose(got[t], want[t], atol=1e-6)


# -- helpers -------------------------------------------------------------------------------------------


def heights(grid: TerrainGrid, data: np.ndarray, mjm: mujoco.MjModel) -> list[np.ndarray]:
  """Each tile's (nrow, ncol) heights in m from hfield values, [r (y), c (x)], as MuJoCo reads
  them: its geom's height plus its value times its heightfield's elevation size."""
  out = []
  for t in range(grid.ntile):
    geom = mjm.geom(f"terrain_{t // grid.ncol}_{grid.cfg.kinds[t % grid.ncol]}")
    h = int(geom.dataid[0])
    nr, nc, adr = int(mjm.hfield_nrow[h]), int(mjm.hfield_ncol[h]), int(mjm.hfield_adr[h])
    out.append(geom.pos[2] + mjm.hfield_size[h, 2] * data[adr : adr + nr * nc].reshape(nr, nc))
  return out


def compiled(cfg: TerrainConfig):
  grid = TerrainGrid(cfg)
  spec = mujoco.MjSpec()
  grid.add_to_spec(spec)
  mjm = spec.compile()
  grid.fill(mjm)
  return grid, mjm


def local_xy(grid: TerrainGrid, t: int = 0):
  """(x, y) of tile t's vertices from its centre, m, each (n, n)."""
  n, L = int(grid.tile_nvert[t]), grid.cfg.tile_size
  s = np.linspace(-L / 2, L / 2, n, dtype=np.float64)
  return np.meshgrid(s, s)  # x varies along columns, y along rows


# -- tests ---------------------------------------------------------------------------------------------


def test_hash_uniform_matches_numpy_bit_for_bit():
  n = 256
  rng = np.random.default_rng(0)
  args = rng.integers(0, 2**20, size=(4, n)).astype(np.int32)

  @wp.kernel
  def k(a: wp.array2d(dtype=int), out: wp.array(dtype=float)):
    i = wp.tid()
    out[i] = terrain_k.uniform(a[0, i], a[1, i], a[2, i], a[3, i])

  out = wp.zeros(n, dtype=float, device="cpu")
  wp.launch(k, dim=n, inputs=[wp.array(args, dtype=int, device="cpu")], outputs=[out], device="cpu")
  ref = np_uniform(args[0].astype(np.uint64), args[1], args[2], args[3])
  np.testing.assert_array_equal(out.numpy(), ref.astype(np.float32))
  assert 0.0 <= ref.min() and ref.max() < 1.0 and abs(ref.mean() - 0.5) < 0.05


@GRIDS
def test_every_kind_matches_its_numpy_twin_at_every_vertex(cells):
  cfg = TerrainConfig(**SMALL, **cells)
  grid, mjm = compiled(cfg)
  got = heights(grid, mjm.hfield_data, mjm)
  for t in range(grid.ntile):
    x, y = local_xy(grid, t)
    level, k = divmod(t, grid.ncol)
    kind = cfg.kinds[k]
    want = np_tile_height(cfg, kind, level / (cfg.levels - 1), t, x, y)
    np.testing.assert_allclose(got[t], want, atol=2e-5, err_msg=f"tile {t}: {kind} level {level}")


def test_heights_at_known_points():
  cfg = TerrainConfig(**SMALL)
  grid, mjm = compiled(cfg)
  z = heights(grid, mjm.hfield_data, mjm)
  n, ncol = cfg.nvert, grid.ncol
  mid = n // 2
  tile = lambda level, kind: level * ncol + cfg.kinds.index(kind)  # noqa: E731
  steps = int(np.floor(cfg.ramp / cfg.stairs_width + 1e-9))  # (2 - 0.5) / 2 / 0.2 -> 3 steps
  assert steps == 3
  for level, d in ((0, 0.0), (2, 1.0)):
    rise = cfg.stairs_lo + (cfg.stairs_hi - cfg.stairs_lo) * d
    np.testing.assert_allclose(z[tile(level, "flat")], 0.0, atol=2e-5)
    # stairs: 0 at the edge, k rises k treads in, the platform `steps` rises up (or down)
    for kind, sign in (("stairs_down", 1), ("stairs_up", -1)):
      zz = z[tile(level, kind)]
      assert zz[0, mid] == pytest.approx(0.0, abs=2e-5) and zz[mid, 0] == pytest.approx(0.0, abs=2e-5)
      assert zz[mid, 3] == pytest.approx(sign * rise, abs=2e-5)  # 0.3 m in: one tread done
      assert zz[mid, mid] == pytest.approx(sign * steps * rise, abs=2e-5)
    slope = cfg.slope_lo + (cfg.slope_hi - cfg.slope_lo) * d
    zs = z[tile(level, "slope")]
    assert zs[mid, 5] == pytest.approx(slope * 0.5, abs=2e-5) and zs[mid, mid] == pytest.approx(
      slope * cfg.ramp, abs=2e-5
    )
    # checker: squares of 0.25 m from the tile's corner, odd ones raised
    h = cfg.checker_lo + (cfg.checker_hi - cfg.checker_lo) * d
    zc = z[tile(level, "checker")]
    assert zc[1, 1] == pytest.approx(0.0, abs=2e-5) and zc[1, 3] == pytest.approx(h, abs=2e-5)
    assert zc[3, 1] == pytest.approx(h, abs=2e-5) and zc[3, 3] == pytest.approx(0.0, abs=2e-5)
    for kind in ("perlin", "checker", "blocks"):  # the spawn platform is flat
      np.testing.assert_allclose(z[tile(level, kind)][mid - 2 : mid + 3, mid - 2 : mid + 3], 0.0, atol=2e-5)


def test_perlin_range_and_blocks_layout():
  cfg = TerrainConfig(**{**SMALL, "kinds": ("perlin", "blocks"), "levels": 2, "platform": 0.0, "perlin_hi": 0.1})
  grid, mjm = compiled(cfg)
  z = heights(grid, mjm.hfield_data, mjm)
  perlin_hard = z[2]  # level 1, amplitude 0.1
  assert np.abs(perlin_hard).max() <= 0.1 + 1e-5 and perlin_hard.std() > 0.01  # in range, not flat
  blocks = z[3]
  x, y = local_xy(grid)
  inside_any = np.zeros_like(x, bool)
  for b in range(cfg.blocks_n):  # every raised vertex lies in some block, every block is raised
    cx, cy = (np_uniform(0, 3, b, 0) - 0.5) * 2.0, (np_uniform(0, 3, b, 1) - 0.5) * 2.0
    hs = 0.5 * (0.2 + 0.4 * np_uniform(0, 3, b, 2))
    inside = (np.abs(x - cx) <= hs) & (np.abs(y - cy) <= hs)
    inside_any |= inside
    if inside.any():
      assert blocks[inside].max() >= cfg.blocks_hi * np_uniform(0, 3, b, 3) - 1e-5
  assert np.all(blocks[~inside_any] == pytest.approx(0.0, abs=2e-5))
  assert 0 <= blocks.min() + 1e-5 and blocks.max() <= cfg.blocks_hi + 1e-5 and inside_any.any()


@GRIDS
def test_mujoco_reads_the_heights_where_the_ground_query_does(cells):
  """mj_ray from above onto the compiled model meets each tile's surface at the height the ground
  query gives, next to random vertices (a ray exactly through a vertex runs along the triangles'
  edges), which fixes rows to y and columns to x, the tile order and the z offset."""
  cfg = TerrainConfig(**SMALL, **cells)
  grid, mjm = compiled(cfg)
  d = mujoco.MjData(mjm)
  mujoco.mj_forward(mjm, d)
  data = wp.array(mjm.hfield_data.astype(np.float32), dtype=float, device="cpu")
  g = grid.ground(data)
  rng = np.random.default_rng(1)
  centres = grid.tile_centres()
  pts = []
  for t in range(grid.ntile):  # vertices, away from the tile's edges (neighbouring tiles meet there)
    r, c = rng.integers(1, grid.tile_nvert[t] - 1, size=(2, 6))
    res = cfg.tile_size / (grid.tile_nvert[t] - 1)
    x0, y0 = centres[t] - 0.5 * cfg.tile_size
    pts += [(x0 + res * ci + 1e-4, y0 + res * ri + 2e-4) for ri, ci in zip(r, c)]
  pts = np.array(pts, np.float64)
  out = wp.zeros(len(pts), dtype=float, device="cpu")
  wp.launch(ground_k.ground_height_kernel, dim=len(pts), inputs=[g, wp.array(pts.astype(np.float32), dtype=wp.vec2, device="cpu")],
            outputs=[out], device="cpu")  # fmt: skip
  geomid = np.zeros(1, np.int32)
  for (x, y), h in zip(pts, out.numpy()):
    dist = mujoco.mj_ray(mjm, d, np.array([x, y, 5.0]), np.array([0.0, 0.0, -1.0]), None, 1, -1, geomid)
    assert dist > 0 and mjm.geom(int(geomid[0])).name.startswith("terrain_")
    assert 5.0 - dist == pytest.approx(h, abs=5e-4), (x, y)  # bilinear and MuJoCo's triangles, 2e-4 m apart


@GRIDS
def test_ground_query_is_bilinear_and_flat_outside_the_grid(cells):
  cfg = TerrainConfig(**SMALL, **cells)
  grid, mjm = compiled(cfg)
  z = heights(grid, mjm.hfield_data.astype(np.float64), mjm)
  rng = np.random.default_rng(2)
  lo, hi = grid.origin - 1.5, -grid.origin + 1.5  # the grid and a margin around it
  pts = rng.uniform(lo, hi, size=(400, 2))
  want = np.zeros(len(pts))
  for i, (x, y) in enumerate(pts):
    u, v = (np.array([x, y]) - grid.origin) / cfg.tile_size
    if not (0 <= u < grid.ncol and 0 <= v < grid.nrow):
      continue
    col, row = int(u), int(v)
    m = grid.tile_nvert[row * grid.ncol + col] - 1
    lx, ly = (u - col) * m, (v - row) * m
    c, r = min(int(lx), m - 1), min(int(ly), m - 1)
    fx, fy = lx - c, ly - r
    zz = z[row * grid.ncol + col]
    want[i] = (1 - fy) * ((1 - fx) * zz[r, c] + fx * zz[r, c + 1]) + fy * (
      (1 - fx) * zz[r + 1, c] + fx * zz[r + 1, c + 1]
    )
  out = wp.zeros(len(pts), dtype=float, device="cpu")
  g = grid.ground(wp.array(mjm.hfield_data.astype(np.float32), dtype=float, device="cpu"))
  wp.launch(ground_k.ground_height_kernel, dim=len(pts), inputs=[g, wp.array(pts.astype(np.float32), dtype=wp.vec2, device="cpu")],
            outputs=[out], device="cpu")  # fmt: skip
  np.testing.assert_allclose(out.numpy(), want, atol=1e-4)
  assert (want == 0).sum() > 20 and (np.abs(want) > 0.01).sum() > 50  # both regions sampled


@GRIDS
@pytest.mark.parametrize("device", ["cpu", CUDA])
def test_regenerating_with_another_seed_writes_in_place(device, cells):
  cfg = TerrainConfig(**SMALL, **cells)
  grid, mjm = compiled(cfg)
  data = wp.array(mjm.hfield_data.astype(np.float32), dtype=float, device=device)
  ptr, before = data.ptr, heights(grid, data.numpy(), mjm)
  grid.regenerate(data, seed=7, device=device)
  after = heights(grid, data.numpy(), mjm)
  assert data.ptr == ptr
  for t in range(grid.ntile):
    x, y = local_xy(grid, t)
    level, k = divmod(t, grid.ncol)
    kind = cfg.kinds[k]
    np.testing.assert_allclose(after[t], np_tile_height(cfg, kind, level / 2, t, x, y, seed=7), atol=2e-5)
    changed = not np.allclose(after[t], before[t], atol=1e-6)
    assert changed == (kind in ("perlin", "blocks")), (t, kind, level)  # the random kinds only


@pytest.mark.parametrize(
  "field, value, says",
  [
    ("kinds", ("flat", "lava"), "--terrain.kinds must be some of"),
    ("resolution", 0.3, "--terrain.resolution must divide"),
    ("fine_resolution", 0.0, "--terrain.fine-resolution must divide"),
    ("fine_kinds", ("stairs",), "--terrain.fine-kinds must be some of"),
    ("levels", 0, "--terrain.levels must lie in [1, 100]"),
    ("platform", 2.0, "--terrain.platform must lie in [0, tile size)"),
    ("stairs_hi", float("nan"), "--terrain.stairs-hi must be finite"),
    ("blocks_size_hi", 0.1, "--terrain.blocks-size-hi must be >= --terrain.blocks-size-lo"),
    ("slope_hi", -0.1, "--terrain.slope-hi must lie in [0, 5]"),
    ("perlin_cell", 0.0, "--terrain.perlin-cell must be > 0"),
    ("blocks_n", 1001, "--terrain.blocks-n must lie in [0, 1000]"),
    # a level range that falls: the curriculum would make the terrain easier as it goes
    ("stairs_lo", 0.2, "--terrain.stairs-hi must be >= --terrain.stairs-lo"),
    ("checker_hi", 0.01, "--terrain.checker-hi must be >= --terrain.checker-lo"),
  ],
)
def test_terrain_config_refuses_nonsense(field, value, says):
  with pytest.raises(ValueError, match=None) as e:
    TerrainConfig(**{**SMALL, field: value}).validate()
  assert str(e.value).startswith(says), str(e.value)
