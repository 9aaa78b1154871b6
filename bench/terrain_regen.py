"""How long regenerating the whole terrain takes: the terrain kernel writing every tile of a
TerrainConfig into a device array, one launch per seed, timed after a warm-up (compilation).

  python bench/terrain_regen.py --out bench/results/terrain_regen.json [--repeats 20] [--device cuda:0]

The grid is g1-rough's default (its stairs at the fine cells) unless the options say otherwise;
`--fine-kinds` with no kind gives every tile --resolution cells. Writes OUT (JSON: device,
versions, the grid's size, ms per regeneration: median, min, max). Issue 19's target: <= 5 ms for
the default grid on one H100/H200.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from common import environment_facts, write_json  # noqa: E402


def main(argv: list[str] | None = None) -> int:
  import mujoco
  import numpy as np
  import warp as wp

  from catwarp.tasks.rough import RoughSections
  from catwarp.terrain import TerrainGrid

  default = RoughSections().terrain  # g1-rough's grid

  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--repeats", type=int, default=20)
  p.add_argument("--device", default=None, help="Warp device; None picks CUDA when present")
  p.add_argument("--levels", type=int, default=default.levels)
  p.add_argument("--resolution", type=float, default=default.resolution)
  p.add_argument("--fine-kinds", nargs="*", default=list(default.fine_kinds),
                 help=f"kinds at --fine-resolution (default g1-rough's: {' '.join(default.fine_kinds)}; none: uniform)")  # fmt: skip
  p.add_argument("--fine-resolution", type=float, default=default.fine_resolution)
  p.add_argument("--out", default="runs/bench/terrain_regen.json")
  a = p.parse_args(argv)
  if a.repeats < 1:
    p.error("--repeats must be >= 1")
  device = a.device or ("cuda:0" if wp.is_cuda_available() else "cpu")
  cfg = dataclasses.replace(
    default, levels=a.levels, resolution=a.resolution, fine_kinds=tuple(a.fine_kinds), fine_resolution=a.fine_resolution
  )
  grid = TerrainGrid(cfg)
  spec = mujoco.MjSpec()
  grid.add_to_spec(spec)
  mjm = spec.compile()
  grid.fill(mjm)
  data = wp.array(mjm.hfield_data.astype(np.float32), dtype=float, device=device)
  grid.regenerate(data, seed=1, device=device)  # compiles the kernel for this device
  wp.synchronize_device(device)
  ms = []
  for seed in range(2, 2 + a.repeats):
    t0 = time.perf_counter()
    grid.regenerate(data, seed=seed, device=device)
    wp.synchronize_device(device)
    ms.append(1e3 * (time.perf_counter() - t0))
  ms.sort()
  out = {
    **environment_facts(), "warp_device": device, "tiles": grid.ntile,
    "vertices": int((grid.tile_nvert.astype(np.int64) ** 2).sum()),
    "config": {"levels": cfg.levels, "kinds": list(cfg.kinds), "tile_size": cfg.tile_size, "resolution": cfg.resolution,
               "fine_kinds": list(cfg.fine_kinds), "fine_resolution": cfg.fine_resolution},
    "repeats": a.repeats, "ms_median": ms[len(ms) // 2], "ms_min": ms[0], "ms_max": ms[-1],
  }  # fmt: skip
  write_json(a.out, out)
  print(
    f"terrain regeneration on {device}: {grid.ntile} tiles, {out['vertices']} vertices, median {out['ms_median']:.2f} ms"
  )
  return 0


if __name__ == "__main__":
  sys.exit(main())
