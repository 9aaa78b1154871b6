"""Box transport sim-to-sim: one exported g1-box policy's trials in MuJoCo-Warp and in MuJoCo C (as
trained, at a finer timestep, with less friction, with a heavier base), on the same targets.

  python bench/sim2sim_box.py --checkpoint runs/g1-box-<stamp> --out bench/results/sim2sim_box

Exports the checkpoint (catwarp/export.py) into OUT. The targets are --bearings bearings spread
evenly over the trained half circle behind the robot, at the trained radius (or --target-distance).
MuJoCo-Warp runs one world per target (tasks/box_eval.py, the deterministic policy); MuJoCo C runs
them one after the other in each --variants row (catwarp/sim2sim_box.py). Both judge a trial the same
way: a success once the box rests on the target pillar with the hands let go and the robot standing,
a fall, or a drop. A box policy keeps the colliders its hand sensors sit on, so the mesh variants of
bench/sim2sim.py are not offered. Writes OUT/sim2sim_box.json (device, versions, one row per
simulator and variant: trials, successes, falls, drops, mean time to success, every trial's
outcome) and prints a markdown table.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from common import environment_facts, write_json  # noqa: E402
from sim2sim import VARIANTS  # noqa: E402

BOX_VARIANTS = ("as-trained", "1ms", "friction-0.5", "mass+15%")


def bearings(n: int) -> list[float]:
  """n bearings from the robot's heading, evenly over the half circle behind it ([pi/2, 3pi/2])."""
  return [math.pi / 2 + math.pi * (i + 0.5) / n for i in range(n)]


def summarize(name: str, outcomes: list[dict]) -> dict:
  """One table row from per-trial outcomes ({success, fell, dropped, success_s})."""
  times = [o["success_s"] for o in outcomes if o["success"]]
  return {
    "name": name, "trials": len(outcomes), "successes": sum(o["success"] for o in outcomes),
    "falls": sum(o["fell"] for o in outcomes), "drops": sum(o["dropped"] for o in outcomes),
    "mean_success_s": float(np.mean(times)) if times else None, "outcomes": outcomes,
  }  # fmt: skip


def warp_row(checkpoint: str, targets: list[float], distance: float | None, seconds: float) -> dict:
  """MuJoCo-Warp, one world per target bearing, on the CPU."""
  from catwarp.tasks.box_eval import BoxCase, evaluate_box

  case = BoxCase("mujoco-warp", target_distance=distance, bearings=tuple(targets))
  result = evaluate_box(checkpoint, case, len(targets), seconds, "cpu", record=len(targets), per_world=True)
  outcomes = [
    {"bearing": b, "success": s is not None, "success_s": s, "fell": f, "dropped": d}
    for b, s, f, d in zip(targets, result["per_world"]["success_s"], result["per_world"]["fell"],
                          result["per_world"]["dropped"])
  ]  # fmt: skip
  return summarize("MuJoCo-Warp", outcomes)


def mujoco_row(model: pathlib.Path, variant: str, targets: list[float], distance: float | None, seconds: float) -> dict:
  """MuJoCo C under `variant`, the targets one after the other."""
  from catwarp.export import Sidecar
  from catwarp.sim2sim import OnnxPolicy
  from catwarp.sim2sim_box import BoxPlayer, transport

  side = Sidecar.load(model.with_suffix(".json"))
  player = BoxPlayer(side, OnnxPolicy(model), VARIANTS[variant])
  outcomes = []
  for b in targets:
    player.set_target(distance, b)
    r = transport(player, seconds)
    outcomes.append({"bearing": b, "success": r["success"], "success_s": r["success_s"], "fell": r["fell"],
                     "dropped": r["dropped"], "final_box_to_target": r["final_box_to_target"]})  # fmt: skip
  return summarize(f"MuJoCo C, {variant}", outcomes)


def table(rows: list[dict]) -> str:
  lines = [
    "| simulator | trials | success | falls | box drops | mean time to success |",
    "|---|---:|---:|---:|---:|---:|",
  ]
  for r in rows:
    t = "-" if r["mean_success_s"] is None else f"{r['mean_success_s']:.2f} s"
    lines.append(f"| {r['name']} | {r['trials']} | {r['successes']} | {r['falls']} | {r['drops']} | {t} |")
  return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--checkpoint", required=True)
  p.add_argument("--bearings", type=int, default=9, help="targets spread over the trained half circle")
  p.add_argument("--target-distance", type=float, default=None, help="m (default: the trained radius)")
  p.add_argument("--seconds", type=float, default=20.0, help="each trial at most")
  p.add_argument("--variants", nargs="+", default=list(BOX_VARIANTS), choices=BOX_VARIANTS)
  p.add_argument("--out", default="runs/bench/sim2sim_box")
  args = p.parse_args(argv)
  if args.bearings < 1 or args.seconds <= 0:
    p.error("--bearings must be >= 1 and --seconds > 0")
  if args.target_distance is not None and not (math.isfinite(args.target_distance) and args.target_distance > 0):
    p.error(f"--target-distance must be a finite distance > 0 m, got {args.target_distance}")

  from catwarp.export import export

  out = pathlib.Path(args.out)
  model, _ = export(args.checkpoint, out)
  targets = bearings(args.bearings)
  rows = []
  t0 = time.perf_counter()
  rows.append(warp_row(args.checkpoint, targets, args.target_distance, args.seconds))
  for variant in args.variants:
    rows.append(mujoco_row(model, variant, targets, args.target_distance, args.seconds))
    print(table(rows[-1:]).splitlines()[-1], flush=True)
  result = {
    **environment_facts(), "checkpoint": str(args.checkpoint), "bearings": targets,
    "target_distance": args.target_distance, "seconds": args.seconds, "wall_s": time.perf_counter() - t0, "rows": rows,
  }  # fmt: skip
  write_json(out / "sim2sim_box.json", result)
  print(table(rows))
  return 0


if __name__ == "__main__":
  sys.exit(main())
