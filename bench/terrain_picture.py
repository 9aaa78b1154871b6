"""A picture of the generated terrain: a top view of the whole grid and a perspective view of one
level's tiles, from the heights the kernels write (computed on Warp's CPU device; no GPU needed).

  python bench/terrain_picture.py --out bench/results/terrain/terrain.png [--level 6] [--seed 0]
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np


def heights(grid, mjm) -> np.ndarray:
  """(nrow x n, ncol x n) heights of the whole grid, m (rows along y, columns along x), each tile
  sampled at n vertices per side, the coarsest of its tiles' (a fine tile shows every other vertex)."""
  n = int(grid.tile_nvert.min())
  tiles = [z[:: (len(z) - 1) // (n - 1), :: (len(z) - 1) // (n - 1)] for z in grid.heights(mjm.hfield_data)]
  z = np.stack(tiles).reshape(grid.nrow, grid.ncol, n, n)
  return z.transpose(0, 2, 1, 3).reshape(grid.nrow * n, grid.ncol * n)


def main(argv: list[str] | None = None) -> int:
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  import mujoco

  from catwarp.terrain import TerrainConfig, TerrainGrid

  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--out", default="runs/bench/terrain.png")
  p.add_argument("--level", type=int, default=6, help="the level drawn in perspective")
  p.add_argument("--seed", type=int, default=0)
  a = p.parse_args(argv)
  cfg = TerrainConfig(seed=a.seed)
  if not 0 <= a.level < cfg.levels:
    p.error(f"--level must lie in [0, {cfg.levels - 1}]")
  grid = TerrainGrid(cfg)
  spec = mujoco.MjSpec()
  grid.add_to_spec(spec)
  mjm = spec.compile()
  grid.fill(mjm)
  z = heights(grid, mjm)
  L, n = cfg.tile_size, int(grid.tile_nvert.min())
  fig = plt.figure(figsize=(15, 7.5))
  ax = fig.add_subplot(1, 2, 1)
  w, h = -2 * grid.origin
  clip = 0.25  # the pyramids saturate; the small kinds' relief stays visible
  im = ax.imshow(z, origin="lower", extent=(-w / 2, w / 2, -h / 2, h / 2), cmap="terrain", vmin=-clip, vmax=clip)
  ax.set_xticks(grid.tile_centres()[: grid.ncol, 0], cfg.kinds, rotation=30, fontsize=8)
  ax.set_yticks(grid.tile_centres()[:: grid.ncol, 1], [f"level {i}" for i in range(grid.nrow)], fontsize=8)
  ax.set_title(
    f"top view: {grid.nrow} levels x {grid.ncol} kinds, {L:g} m tiles, {cfg.resolution:g} m grid", fontsize=10
  )
  fig.colorbar(im, ax=ax, shrink=0.7, label=f"height (m), clipped to +-{clip:g}")
  ax3 = fig.add_subplot(1, 2, 2, projection="3d")
  shown = [k for k in ("perlin", "checker", "blocks", "stairs_down") if k in cfg.kinds]
  cols = [cfg.kinds.index(k) for k in shown]
  row = np.concatenate([z[a.level * n : (a.level + 1) * n, c * n : (c + 1) * n] for c in cols], 1)
  xs = np.linspace(0, L * len(cols), row.shape[1])
  ys = np.linspace(0, L, n)
  X, Y = np.meshgrid(xs, ys)
  ax3.plot_surface(X, Y, row, cmap="terrain", vmin=-clip, vmax=2 * clip, linewidth=0, antialiased=False,
                   rcount=n, ccount=row.shape[1])  # fmt: skip
  ax3.set_box_aspect((L * len(cols), L, 0.25 * L * len(cols) * max(np.ptp(row), 0.1) / L))
  ax3.view_init(elev=40, azim=-65)
  ax3.set_title(f"level {a.level} of {grid.nrow - 1}: {', '.join(shown)} (left to right)", fontsize=10)
  ax3.set_axis_off()
  fig.tight_layout()
  out = pathlib.Path(a.out)
  out.parent.mkdir(parents=True, exist_ok=True)
  fig.savefig(out, dpi=100)
  print(f"wrote {out}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
