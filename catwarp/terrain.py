"""The rough-terrain grid on the host side: its config, its heightfields and geoms in the MjSpec,
writing and regenerating their heights (kernels/terrain.py), and the ground query over it.

Tile (level, kind) is index level x len(kinds) + kind, its own heightfield `terrain_<level>_<kind>`
on a geom of the world body; the grid is centred on the origin, levels along +y, kinds along +x,
and flat heightfields `terrain_border_*` at z = 0 surround it. Every world shares the grid (worlds
do not see each other); a world's spawn origin picks its tile.

The borders are heightfields rather than boxes so that the ground is one geom type: the robot's
colliders then meet no box of the world, and MuJoCo-Warp builds no box-box (convex), sphere-box
or capsule-box narrowphase for them. With box borders, g1-rough's model had those three pair types
(156 geom pairs of the robot against the four borders) for ground a robot reaches only past the
grid's last tile: a convex narrowphase kernel launched every substep and, on every process's first
step, the host-side code generation of a larger primitive narrowphase.
"""

from __future__ import annotations

import dataclasses
from typing import Annotated

import mujoco
import numpy as np
import tyro
import warp as wp

from catwarp.config import require, require_finite
from catwarp.kernels import ground as ground_k
from catwarp.kernels import terrain as terrain_k

SECTION = "terrain"
BORDER_ELEVATION = 0.01
"""The border heightfields' elevation (MuJoCo's size[2]), m: their heights are all 0, so it only
bounds their geoms' boxes for the broadphase."""


@dataclasses.dataclass
class GridOptions:
  """The grid's own options; TerrainConfig adds every kind's (kernels/terrain.py's KIND_TABLE)."""

  kinds: tuple[str, ...] = terrain_k.KINDS
  """Tile kinds, one column each (kernels/terrain.py's KIND_TABLE describes each)."""
  levels: int = 10
  """Difficulty levels, one row each."""
  tile_size: float = 8.0
  """Side of a square tile, m."""
  resolution: float = 0.1
  """Distance between heightfield vertices, m (tile_size / resolution must be a whole number)."""
  fine_kinds: tuple[str, ...] = ()
  """Kinds whose tiles take --terrain.fine-resolution instead: edges sharper than one cell (a stair
  riser is a ramp one cell long) at the cost of more triangles only where they are needed."""
  fine_resolution: float = 0.05
  """Distance between the vertices of the fine kinds' heightfields, m (as --terrain.resolution)."""
  platform: float = 2.0
  """Side of the flat square at each tile's centre where worlds spawn, m."""
  border: float = 10.0
  """Width of the flat ground (z = 0) around the grid, m."""
  base: float = 0.5
  """Depth of each heightfield's solid below its lowest height, m."""
  seed: int = 0
  """Seed of the random kinds (perlin, blocks); regenerate() takes another."""

  @property
  def nvert(self) -> int:
    """Vertices per side of a tile at --terrain.resolution."""
    return round(self.tile_size / self.resolution) + 1

  def kind_nvert(self, kind: str) -> int:
    """Vertices per side of a tile of `kind`."""
    return round(self.tile_size / self.fine_resolution) + 1 if kind in self.fine_kinds else self.nvert

  @property
  def ramp(self) -> float:
    """The run from a tile's edge to its platform, m."""
    return max(0.5 * (self.tile_size - self.platform), 0.0)

  def z_range(self) -> tuple[float, float]:
    """(z_min, z_max): every height any tile of these kinds can take, with 1 cm to spare, m."""
    ranges = [(0.0, 0.0)] + [terrain_k.KIND_TABLE[terrain_k.KINDS.index(k)].z_range(self) for k in self.kinds]
    return min(lo for lo, _ in ranges) - 0.01, max(hi for _, hi in ranges) + 0.01

  def tile_z_range(self, kind: str, difficulty: float) -> tuple[float, float]:
    """(z_min, z_max): every height a tile of `kind` at `difficulty` in [0, 1] can take, whatever
    the seed, with 1 cm to spare, m. The kind's range at the last level, with each of its levelled
    options at this level's value instead."""
    k = terrain_k.KIND_TABLE[terrain_k.KINDS.index(kind)]
    at_level = {
      f"{p.name}_hi": getattr(self, f"{p.name}_lo") + (getattr(self, f"{p.name}_hi") - getattr(self, f"{p.name}_lo")) * difficulty
      for p in k.params
      if isinstance(p, terrain_k.Ranged) and p.levelled
    }  # fmt: skip
    lo, hi = k.z_range(dataclasses.replace(self, **at_level))
    return min(lo, 0.0) - 0.01, max(hi, 0.0) + 0.01

  def validate(self) -> None:
    require_finite(self, SECTION)
    unknown = [k for k in self.kinds if k not in terrain_k.KINDS]
    require(
      bool(self.kinds) and not unknown, SECTION, "kinds", f"must be some of {', '.join(terrain_k.KINDS)}", self.kinds
    )
    require(len(set(self.kinds)) == len(self.kinds), SECTION, "kinds", "must not repeat a kind", self.kinds)
    require(1 <= self.levels <= 100, SECTION, "levels", "must lie in [1, 100]", self.levels)
    require(0.5 <= self.tile_size <= 50.0, SECTION, "tile_size", "must lie in [0.5, 50] m", self.tile_size)
    for name in ("resolution", "fine_resolution"):
      res = getattr(self, name)
      cells = self.tile_size / res if res > 0 else -1.0
      require(
        2 <= cells <= 1000 and abs(cells - round(cells)) < 1e-6, SECTION, name,
        "must divide --terrain.tile-size into 2 to 1000 cells", res,
      )  # fmt: skip
    odd = [k for k in self.fine_kinds if k not in terrain_k.KINDS]
    require(not odd, SECTION, "fine_kinds", f"must be some of {', '.join(terrain_k.KINDS)}", self.fine_kinds)
    require(0.0 <= self.platform < self.tile_size, SECTION, "platform", "must lie in [0, tile size)", self.platform)
    for name in ("border", "base"):
      require(getattr(self, name) > 0, SECTION, name, "must be > 0", getattr(self, name))
    require(0 <= self.seed <= 2**31 - 1, SECTION, "seed", "must lie in [0, 2^31 - 1]", self.seed)
    for param in terrain_k.kind_params():  # every kind's options, used or not: a config is whole
      for name, rule, value in param.problems(self):
        require(False, SECTION, name, rule, value)


def _kind_fields() -> list[tuple]:
  """TerrainConfig's fields beyond GridOptions': each kind's options, with their help lines."""
  out = []
  for param in terrain_k.kind_params():
    for name, default, doc in param.fields():
      typ = int if isinstance(default, int) else float
      out.append((name, Annotated[typ, tyro.conf.arg(help=doc)], dataclasses.field(default=default)))
  return out


TerrainConfig = dataclasses.make_dataclass(
  "TerrainConfig",
  _kind_fields(),
  bases=(GridOptions,),
  namespace={
    "__module__": __name__,
    "__doc__": "A grid of heightfield tiles: rows are difficulty levels, columns are kinds. Each kind's "
    "options come from its KIND_TABLE entry; a `*_lo` / `*_hi` pair grows linearly from level 0 to the last.",
  },
)


class TerrainGrid:
  """The tiles of a TerrainConfig: add them to a spec, fill a compiled model's heights, regenerate
  them on the device, and answer the ground query. Shapes: ntile = levels x len(kinds)."""

  def __init__(self, cfg: TerrainConfig):
    cfg.validate()
    self.cfg = cfg
    self.nrow, self.ncol = cfg.levels, len(cfg.kinds)
    self.ntile = self.nrow * self.ncol
    self.tile_nvert = np.array([cfg.kind_nvert(cfg.kinds[t % self.ncol]) for t in range(self.ntile)], np.int32)
    """(ntile,) vertices per side of each tile's heightfield."""
    self.nmax = int(self.tile_nvert.max())
    self.z_min, self.z_max = cfg.z_range()
    level = np.repeat(np.arange(self.nrow), self.ncol)
    self.tile_kind = np.tile([terrain_k.KINDS.index(k) for k in cfg.kinds], self.nrow).astype(np.int32)
    self.tile_difficulty = (level / max(self.nrow - 1, 1)).astype(np.float32)
    self.tile_z = np.array(
      [cfg.tile_z_range(terrain_k.KINDS[k], float(d)) for k, d in zip(self.tile_kind, self.tile_difficulty)],
      np.float32,
    ).reshape(self.ntile, 2)
    """(ntile, 2) each tile's (z_min, z_max), m: its heightfield spans just that (its geom at z_min),
    so MuJoCo-Warp's broadphase drops the body parts above a tile's relief before the narrowphase."""
    self.origin = np.array([-0.5 * self.ncol * cfg.tile_size, -0.5 * self.nrow * cfg.tile_size], np.float32)
    self.tile_adr: np.ndarray | None = None
    """(ntile,) each tile's hfield_adr in the compiled model, set by fill()."""
    self._tiles: dict[str, list[wp.array]] = {}  # device -> _tile_inputs()

  def tile_name(self, t: int) -> str:
    """The name of tile t's heightfield and of its geom."""
    level, kind = divmod(t, self.ncol)
    return f"terrain_{level}_{self.cfg.kinds[kind]}"

  def tile_centres(self) -> np.ndarray:
    """(ntile, 2) x, y of each tile's centre, m."""
    t = np.arange(self.ntile)
    col, row = t % self.ncol, t // self.ncol
    return self.origin + self.cfg.tile_size * np.stack([col + 0.5, row + 0.5], 1).astype(np.float32)

  def params(self, seed: int | None = None) -> terrain_k.TerrainParams:
    c, p = self.cfg, terrain_k.TerrainParams()
    p.tile_size, p.platform = c.tile_size, c.platform
    p.seed = c.seed if seed is None else seed
    for name in terrain_k.TerrainParams.vars:  # the generator's settings, by their config names
      if hasattr(c, name) and name not in ("tile_size", "platform", "seed"):
        setattr(p, name, getattr(c, name))
    return p

  # -- the model ---------------------------------------------------------------------------------------

  def add_to_spec(self, spec: mujoco.MjSpec) -> None:
    """A heightfield and its geom per tile, and the four border heightfields, on the world body
    (contype 1, as the floor: the ground the feet touch). The tiles' heights are zero until fill();
    the borders' stay zero: flat ground at z = 0 over a solid `base` deep."""
    c, world = self.cfg, spec.worldbody
    half = 0.5 * c.tile_size
    for t, (x, y) in enumerate(self.tile_centres()):
      name = self.tile_name(t)
      z_lo, z_hi = (float(z) for z in self.tile_z[t])
      n = int(self.tile_nvert[t])
      spec.add_hfield(
        name=name, size=[half, half, z_hi - z_lo, c.base], nrow=n, ncol=n, userdata=np.zeros(n * n, np.float32).tolist()
      )
      world.add_geom(
        name=name, type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname=name, pos=[x, y, z_lo],
        contype=1, conaffinity=0, rgba=[0.55, 0.52, 0.48, 1],
      )  # fmt: skip
    w, h = -2 * self.origin  # the grid's extent, m
    b = c.border
    for name, cx, cy, sx, sy in (
      ("xneg", -0.5 * (w + b), 0.0, 0.5 * b, 0.5 * h + b), ("xpos", 0.5 * (w + b), 0.0, 0.5 * b, 0.5 * h + b),
      ("yneg", 0.0, -0.5 * (h + b), 0.5 * w, 0.5 * b), ("ypos", 0.0, 0.5 * (h + b), 0.5 * w, 0.5 * b),
    ):  # fmt: skip
      # 2 x 2 vertices, all at height 0: MuJoCo wants an elevation > 0, which a zero height never uses
      spec.add_hfield(
        name=f"terrain_border_{name}", size=[sx, sy, BORDER_ELEVATION, c.base], nrow=2, ncol=2, userdata=[0.0] * 4
      )
      world.add_geom(
        name=f"terrain_border_{name}", type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname=f"terrain_border_{name}",
        pos=[cx, cy, 0.0], contype=1, conaffinity=0, rgba=[0.5, 0.5, 0.5, 1],
      )  # fmt: skip

  def fill(self, mjm: mujoco.MjModel) -> None:
    """Write every tile's heights into the compiled model's hfield_data (computed by the kernel on
    Warp's CPU device). MuJoCo normalises the data given to a spec, so the values go in after."""
    ids = [mjm.hfield(self.tile_name(t)).id for t in range(self.ntile)]
    if not np.array_equal(mjm.hfield_nrow[ids], self.tile_nvert) or not np.array_equal(
      mjm.hfield_ncol[ids], self.tile_nvert
    ):
      raise ValueError("terrain: the model's tile heightfields are not this grid's")
    self.tile_adr = mjm.hfield_adr[ids].astype(np.int32)
    self._tiles.clear()
    data = wp.array(mjm.hfield_data.astype(np.float32), dtype=float, device="cpu")
    self._launch(data, "cpu", self.cfg.seed)
    mjm.hfield_data[:] = data.numpy()

  def regenerate(self, hfield_data: wp.array, seed: int, device: str, stream=None) -> None:
    """Every tile again with another seed, written in place into a device's hfield_data (the
    Model's array: a captured graph that reads it stays valid). One launch, no recompilation."""
    from catwarp.env import scoped

    with scoped(device, stream):
      self._launch(hfield_data, device, seed)

  def _tile_inputs(self, device: str) -> list[wp.array]:
    """The per-tile arrays (kind, difficulty, hfield address, z range, vertices per side) on `device`,
    uploaded once per device (not at every regeneration) and shared by the generator and the ground
    query."""
    if self.tile_adr is None:
      raise RuntimeError("terrain: fill() the compiled model first")
    device = str(device)
    if device not in self._tiles:
      arr = lambda x, dt: wp.array(x, dtype=dt, device=device)  # noqa: E731
      self._tiles[device] = [
        arr(self.tile_kind, int), arr(self.tile_difficulty, float), arr(self.tile_adr, int),
        arr(self.tile_z, wp.vec2), arr(self.tile_nvert, int),
      ]  # fmt: skip
    return self._tiles[device]

  def _launch(self, data: wp.array, device: str, seed: int) -> None:
    wp.launch(
      terrain_k.terrain_kernel,
      dim=(self.ntile, self.nmax, self.nmax),
      inputs=[self.params(seed), *self._tile_inputs(device)],
      outputs=[data],
      device=device,
    )

  def ground(self, hfield_data: wp.array) -> ground_k.Ground:
    """The ground query over this grid, reading `hfield_data` (the Model's, on its device)."""
    _, _, adr, tile_z, nvert = self._tile_inputs(hfield_data.device)
    g = ground_k.Ground()
    g.kind, g.height = ground_k.TILES, 0.0
    g.data, g.tile_adr, g.tile_nvert, g.tile_z = hfield_data, adr, nvert, tile_z
    g.tile_size, g.nrow, g.ncol = self.cfg.tile_size, self.nrow, self.ncol
    g.origin = wp.vec2(float(self.origin[0]), float(self.origin[1]))
    return g

  def heights(self, hfield_data: np.ndarray) -> list[np.ndarray]:
    """Each tile's heights in m, (n, n) [r (y), c (x)] with n = tile_nvert[t], from a model's
    hfield_data (MuJoCo's values)."""
    if self.tile_adr is None:
      raise RuntimeError("terrain: fill() the compiled model first")
    data, out = np.asarray(hfield_data), []
    for t, (adr, n) in enumerate(zip(self.tile_adr, self.tile_nvert)):
      lo, hi = (self.tile_z[t, i].astype(data.dtype) for i in (0, 1))
      out.append(lo + (hi - lo) * data[adr : adr + n * n].reshape(n, n))
    return out
