"""Evaluate a box-transport checkpoint (g1-box, paper Sec. VI): the success rate at the nominal box
size, a box-size sweep, a long transport (Fig. 5) and a waypoint run (Fig. 6); JSON and a PNG of
top-down paths.

  python bench/box_eval.py --checkpoint runs/g1-box-<stamp> --out bench/results/box_eval

Writes OUT/box_eval.json (device, versions, one row per case: trials, success rate, falls, box
drops, the share still holding the box at the end, the median closest approach, mean time to
success; after a success, the share whose box stays on the target and the robot's median speed;
the recorded worlds' paths and traces every 0.1 s), OUT/box_paths.png and OUT/box_trace.png (speed, the distance as seen and the box's height against time). The G1's
sizes are the paper's x 0.75 (tasks/box.py, PAPER_H1_SCENE): sizes 11-24 cm for the paper's 15-32,
3 m for its 4 m.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from common import environment_facts, write_json  # noqa: E402

SIZES = (0.11, 0.15, 0.19, 0.22, 0.24)
WAYPOINTS = ((-0.8, 0.3), (-1.8, 1.2), (-2.4, 2.4))
TARGET_SUCCESS = 0.8


def cases(args):
  from catwarp.tasks.box_eval import BoxCase

  out = [(BoxCase("nominal"), args.trials)]
  out += [(BoxCase(f"size {s:.2f} m", box_size=s), args.sweep_trials) for s in args.sizes]
  out += [(BoxCase(f"grip friction {f:g}", grip_friction=f), args.sweep_trials) for f in args.grip_frictions]
  out += [(BoxCase(f"long {args.long_distance:g} m", target_distance=args.long_distance), args.sweep_trials)]
  out += [(BoxCase("waypoints", waypoints=WAYPOINTS), args.sweep_trials)]
  return out


def plot(rows: list[dict], path: pathlib.Path) -> None:
  """Top-down paths of the recorded worlds of the long and waypoint cases (each from its start,
  turned so that it starts facing +x), the targets they walked to."""
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  import numpy as np

  shown = [r for r in rows if r["name"].startswith(("long", "waypoints", "nominal"))]
  fig, axes = plt.subplots(1, len(shown), figsize=(5 * len(shown), 5))
  for ax, row in zip(np.atleast_1d(axes), shown):
    for walked, aimed in zip(row["paths"], row["targets"]):
      p, t = np.asarray(walked, dtype=float), np.asarray(aimed, dtype=float)  # NaN after a trial ended
      ax.plot(p[:, 0] - p[0, 0], p[:, 1] - p[0, 1], lw=1)
      ax.scatter(t[:, 0] - p[0, 0], t[:, 1] - p[0, 1], s=4, marker="x", alpha=0.3)
    ax.set_aspect("equal")
    ax.set_title(f"{row['name']}: success {100 * row['success_rate']:.0f} %", fontsize=9)
    ax.grid(alpha=0.3)
    ax.set_xlabel("x (m, world frame from each start)")
  fig.tight_layout()
  fig.savefig(path, dpi=110)
  plt.close(fig)


def plot_trace(rows: list[dict], path: pathlib.Path) -> None:
  """How the recorded worlds of the nominal, long and waypoint cases went, against time: the base's
  speed over the ground, the box-to-target distance the policy sees (Fig. 5) and the box's height
  (a drop: it falls under the pillar's top). Each world's line ends where its episode did."""
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  import numpy as np

  shown = [r for r in rows if r["name"].startswith(("long", "waypoints", "nominal"))]
  keys = (("base_speed", "base speed (m/s)"), ("seen_distance", "box to target, as seen (m)"),
          ("box_height", "box height (m)"))  # fmt: skip
  fig, axes = plt.subplots(len(keys), len(shown), figsize=(5 * len(shown), 2.6 * len(keys)), squeeze=False)
  for j, row in enumerate(shown):
    trace = row["trace"]
    t = row["trace_dt_s"] * (1 + np.arange(len(trace["box_height"][0])))
    for i, (key, label) in enumerate(keys):
      ax = axes[i, j]
      for series in trace[key]:
        ax.plot(t, np.asarray(series, dtype=float), lw=0.8)
      ax.set_ylabel(label, fontsize=8)
      ax.grid(alpha=0.3)
    axes[0, j].set_title(f"{row['name']}: success {100 * row['success_rate']:.0f} %", fontsize=9)
    axes[-1, j].set_xlabel("time (s)")
  fig.tight_layout()
  fig.savefig(path, dpi=100)
  plt.close(fig)


def evaluate_all(checkpoint: str, args) -> dict:
  """Every case of `args` on `checkpoint`: the JSON-ready result (written and plotted by main)."""
  from catwarp.tasks.box_eval import evaluate_box

  rows = []
  for case, trials in cases(args):
    row = evaluate_box(checkpoint, case, trials, args.duration_s, args.device, record=args.record)
    rows.append(row)
    closest = "-" if row["closest_median_m"] is None else f"{row['closest_median_m']:.2f} m"
    after = "" if row["kept_on_target"] is None else (
      f"  placed {row['placed_median_m']:.3f} m  kept {100 * row['kept_on_target']:5.1f} %"
      f"  after {row['after_success_speed_mps']:.2f} m/s"
    )  # fmt: skip
    print(f"{row['name']:<16} success {100 * row['success_rate']:5.1f} %  falls {100 * row['falls']:5.1f} %  "
          f"drops {100 * row['box_drops']:5.1f} %  held {100 * row['held_at_end']:5.1f} %  closest {closest}{after}  "
          f"({row['trials']} trials, {row['wall_s']:.0f} s)", flush=True)  # fmt: skip
  nominal = rows[0]
  return {
    **environment_facts(), "checkpoint": str(checkpoint), "duration_s": args.duration_s, "cases": rows,
    "target_success": TARGET_SUCCESS, "passed": {"nominal_success": nominal["success_rate"] >= TARGET_SUCCESS},
  }  # fmt: skip


def parser() -> argparse.ArgumentParser:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--checkpoint", required=True)
  p.add_argument("--trials", type=int, default=250, help="trials of the nominal case")
  p.add_argument("--sweep-trials", type=int, default=64, help="trials of every other case")
  p.add_argument("--duration-s", type=float, default=20.0)
  p.add_argument("--sizes", type=float, nargs="+", default=list(SIZES))
  p.add_argument(
    "--grip-frictions", type=float, nargs="*", default=[0.5], help="cases with the grip's friction at each"
  )
  p.add_argument("--long-distance", type=float, default=3.0)
  p.add_argument("--record", type=int, default=8, help="worlds whose paths are kept per case")
  p.add_argument("--device", default=None)
  p.add_argument("--out", default="runs/bench/box_eval")
  return p


def main(argv: list[str] | None = None) -> int:
  p = parser()
  args = p.parse_args(argv)
  if (min(args.trials, args.sweep_trials) < 1 or args.duration_s <= 0 or min(args.sizes) <= 0 or args.long_distance <= 0
      or min(args.grip_frictions, default=1.0) <= 0):  # fmt: skip
    p.error("--trials, --sweep-trials, --duration-s, --sizes, --grip-frictions and --long-distance must be > 0")
  out = pathlib.Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  result = evaluate_all(args.checkpoint, args)
  write_json(out / "box_eval.json", result)
  plot(result["cases"], out / "box_paths.png")
  plot_trace(result["cases"], out / "box_trace.png")
  print(f"wrote {out / 'box_eval.json'}, {out / 'box_paths.png'} and {out / 'box_trace.png'}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
