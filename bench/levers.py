"""Levers on time to walk: the same budget and seeds under several sets of training options.

  python bench/levers.py --budgets 90 --seeds 0 --out bench/results/levers \
      --variant base= --variant turns="--velocity.single-axis-fraction 0.3" --variant kl02="--ppo.desired-kl 0.02"

Each --variant NAME=OPTIONS is one time_to_walk table in OUT/NAME (fresh `catwarp train` processes,
the suite on each checkpoint, --all-budgets), so an interrupted sweep resumes variant by variant
and row by row. OUT/levers.json and OUT/levers.md then compare the variants at each (seed, budget):
walks, targets met, the worst grid errors (v_xy, yaw rate), falls after the 0.6 m/s kick, when the
training tracking term first reached 0.7, its largest fall afterwards, iterations and env-steps/s.
Measure the baseline in the same sweep, on the same machine: the rows compare only there.
--task g1-rough screens on rough terrain (the terrain suite judges; the table adds the verdict on
the paper's four kinds and the curriculum's mean level in the last minute); --keep-checkpoints
keeps each run's policy for a longer suite (`bench/gpu_evidence.sh roughlevers`, then `suite`).
--gpus N (or all) runs every (variant, seed) side by side, one per GPU at a time (time_to_walk.py's
--gpus, over all the variants at once; logs in OUT/logs).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import shlex
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

import time_to_walk  # noqa: E402
from common import fan_out, gpu_slots, write_json  # noqa: E402


def parse(argv: list[str] | None):
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--variant", action="append", default=[], metavar="NAME=OPTIONS", help="a set of train options")
  p.add_argument("--task", default="g1-flat", help="the task every variant trains (g1-rough: its terrain suite)")
  p.add_argument("--keep-checkpoints", action="store_true", help="keep each run's model.pt (OUT/NAME/runs/RUN/)")
  p.add_argument("--seeds", type=int, nargs="+", default=[0])
  p.add_argument("--budgets", type=float, nargs="+", default=[90])
  p.add_argument("--nworld", type=int, default=4096)
  p.add_argument("--device", default=None)
  p.add_argument("--out", default="runs/bench/levers")
  p.add_argument("--gpus", default="1", help="GPUs to spread the (variant, seed) runs over: N or all")
  args = p.parse_args(argv)
  variants = {}
  for v in args.variant:
    name, sep, opts = v.partition("=")
    if not sep or not name or not name.replace("-", "").replace("_", "").isalnum():
      p.error(f"--variant needs NAME=OPTIONS with a plain NAME, got {v!r}")
    if name in variants:
      p.error(f"--variant {name} given twice")
    variants[name] = shlex.split(opts)
  if not variants:
    p.error("--variant: give at least one (base= for the defaults)")
  time_to_walk.check_task(p, args.task)
  return args, variants


def summary_row(name: str, row: dict) -> dict:
  v_xy, yaw = time_to_walk.worst_grid_errors(row)
  push = [c for c in row["cases"] if c.get("push") == 0.6]
  s = row["stability"]
  return {
    "variant": name, "seed": row["seed"], "budget_s": row["budget_s"], "walks": row["walks"],
    "targets_met": row["targets_met"], "worst_v_xy_error": v_xy, "worst_yaw_rate_error": yaw,
    "falls_after_push_0.6": push[0].get("falls_after_push") if push else None,
    "first_reached_s": s.get("first_reached_s"), "max_drop_after_reached": s.get("max_drop_after_reached"),
    "iterations": row["iterations"], "env_steps_per_s": row["env_steps_per_s_mean"],
    **terrain_figures(row),
  }  # fmt: skip


def terrain_figures(row: dict) -> dict:
  """A terrain row's own figures: the verdict on the paper's four kinds alone and the curriculum's
  mean level over its last minute; {} on flat ground."""
  if "terrain" not in row:
    return {}
  paper = row["terrain"].get("paper_kinds", {}).get("passed", {})
  minutes = row.get("curriculum", {}).get("per_minute", [])
  return {"paper_kinds_walks": paper.get("walks"), "final_level": minutes[-1]["terrain_level"] if minutes else None}


def markdown(rows: list[dict]) -> str:
  def f(x, fmt, unit=""):
    return "-" if x is None or x != x else format(x, fmt) + unit  # None or NaN: not measured

  terrain = any("final_level" in r for r in rows)  # rough terrain: two more columns
  lines = [
    "| variant | seed | budget | walks | targets | worst v_xy (m/s) | worst yaw (rad/s) | falls after 0.6 kick | tracking 0.7 at | largest fall | iterations | env-steps/s |"
    + (" paper's kinds | final level |" if terrain else ""),
    "|---|---:|---:|:-:|---:|---:|---:|---:|---:|---:|---:|---:|" + (":-:|---:|" if terrain else ""),
  ]
  for r in rows:
    yes = {True: "yes", False: "no", None: "-"}
    lines.append(
      f"| {r['variant']} | {r['seed']} | {r['budget_s']:g} s | {'yes' if r['walks'] else 'no'} | {r['targets_met']} | "
      f"{f(r['worst_v_xy_error'], '.3f')} | {f(r['worst_yaw_rate_error'], '.3f')} | {f(r['falls_after_push_0.6'], '.1%')} | "
      f"{f(r['first_reached_s'], '.0f', ' s')} | {f(r['max_drop_after_reached'], '.3f')} | {r['iterations']} | {r['env_steps_per_s'] / 1e3:.0f}k |"
      + (f" {yes[r.get('paper_kinds_walks')]} | {f(r.get('final_level'), '.2f')} |" if terrain else "")
    )
  return "\n".join(lines) + "\n"


def spread(variants: dict[str, list[str]], argv_of, out: pathlib.Path, gpus: list[str]) -> None:
  """Every (variant, seed) with budgets left as one job on one of `gpus`, merged into its variant's
  table as it ends; raises SystemExit naming the failures once the others are done."""
  jobs, owner, failed = {}, {}, []
  for name, opts in variants.items():
    targs, ttrain = time_to_walk.parse(argv_of(name) + opts)
    for seed_name, job in time_to_walk.seed_parts(targs, ttrain, out / name).items():
      jobs[f"{name}_{seed_name}"] = job
      owner[f"{name}_{seed_name}"] = (name, targs, seed_name)

  def merge(job: str, rc: int) -> None:
    name, targs, seed_name = owner[job]
    time_to_walk.merge_part(targs, out / name, seed_name, rc, failed, out / "logs" / f"{job}.log")

  if jobs:
    print(f"levers: {len(jobs)} runs over GPUs {','.join(gpus)}", flush=True)
    fan_out(jobs, gpus, out / "logs", merge)
  if failed:
    raise SystemExit(f"levers: {len(failed)} run(s) failed, the rest is in the tables: " + "; ".join(failed))


def main(argv: list[str] | None = None) -> int:
  args, variants = parse(argv)
  out = pathlib.Path(args.out)
  out.mkdir(parents=True, exist_ok=True)

  def argv_of(name: str) -> list[str]:
    return ["--task", args.task, "--seeds", *map(str, args.seeds), "--budgets", *(f"{b:g}" for b in args.budgets),
            "--all-budgets", "--nworld", str(args.nworld), "--out", str(out / name)] + (
            ["--device", args.device] if args.device else []) + (["--keep-checkpoints"] if args.keep_checkpoints else [])  # fmt: skip

  gpus = gpu_slots(args.gpus)
  if len(gpus) > 1:
    spread(variants, argv_of, out, gpus)
  rows = []
  for name, opts in variants.items():
    time_to_walk.main(argv_of(name) + opts)  # after spread(): only tables the rows measured
    table = json.loads((out / name / "time_to_walk.json").read_text())
    for seed in args.seeds:
      for budget in sorted(args.budgets):
        rows.append(summary_row(name, table["rows"][time_to_walk.key(seed, budget)]))
    write_json(out / "levers.json", {"device": table["device"], "variants": variants, "rows": rows})
    (out / "levers.md").write_text(markdown(rows))
  print(markdown(rows), end="")
  return 0


if __name__ == "__main__":
  sys.exit(main())
