"""Time to walk: for each seed, the smallest training budget whose policy passes the evaluation suite.

  python bench/time_to_walk.py --seeds 0 1 2 --budgets 30 60 90 120 180 240 --out bench/results/time_to_walk

For each seed, budgets are tried from the smallest up: each is a fresh `catwarp train` process (as a
user runs it) with --run.max-time-s BUDGET, then the suite (catwarp/suite.py) on its checkpoint.
A seed stops at its first budget that walks (--all-budgets measures every one). The table is
written after every run and a run that is already in it is not measured again, so an interrupted
table resumes where it stopped; partial tables are valid output.

OUT/time_to_walk.json: device, versions, the train arguments, one row per (seed, budget) with its
training time, its warm-up (compilation, apart from the budget), its start-up (process wall time
minus training), the suite's figures and the stability figures (a terrain task's with its
`curriculum` per minute and its mean level in `curve`), and `seeds`: per seed its
`smallest_budget_s` (null when no measured budget walked). OUT/time_to_walk.png: the targets met
against the budget, one line per seed; OUT/curves.png: the training curves of the measured runs.

--gpus N (or all) measures the seeds side by side, one seed per GPU at a time: each seed is its own
process of this script (OUT/parts/seedS, its log in OUT/logs/seedS.log) that walks its budgets as
above, merged into the table as it ends. A failed seed is reported at the end; the others go on.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import shutil
import subprocess
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from common import environment_facts, fan_out, gpu_slots, last_line, move_runs, remove_part, write_json  # noqa: E402
from train_eval import (  # noqa: E402
  add_grid_options,
  check_grid_options,
  curriculum_figures,
  summarize_run,
)
from train_eval import suite_config as train_eval_suite_config  # noqa: E402

from catwarp import suite  # noqa: E402

TARGET_KEYS = ("v_xy_error", "yaw_rate_error", "no_falls", "push_0.6")
"""The flat suite's targets; a terrain task's suite has its own (every key of its `passed` but `walks`)."""


def parse(argv: list[str] | None):
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--task", default="g1-flat")
  p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
  p.add_argument("--budgets", type=float, nargs="+", default=[30, 60, 90, 120, 180, 240])
  p.add_argument("--nworld", type=int, default=4096)
  p.add_argument("--all-budgets", action="store_true", help="measure every budget, not only up to the first that walks")
  p.add_argument("--plot-only", action="store_true", help="only redraw OUT's PNGs from its table (any machine)")
  p.add_argument("--suite-trials", type=int, default=64)
  p.add_argument("--protocol-trials", type=int, default=250)
  p.add_argument("--suite-duration-s", type=float, default=20.0)
  p.add_argument("--keep-checkpoints", action="store_true", help="keep every run's model.pt (else only the rows)")
  p.add_argument("--out", default="bench/results/time_to_walk")
  p.add_argument("--device", default=None)
  p.add_argument("--gpus", default="1", help="GPUs to spread the seeds over, one seed each at a time: N or all")
  add_grid_options(p)
  args, train_args = p.parse_known_args(argv)
  if not args.seeds or not args.budgets or min(args.budgets) <= 0 or args.nworld < 1:
    p.error("--seeds and --budgets need values, budgets > 0, --nworld >= 1")
  check_task(p, args.task)
  check_grid_options(p, suite_config(args), args.task)
  return args, train_args


def check_task(p: argparse.ArgumentParser, task: str) -> None:
  """--task names a registered task: a one-line error before any training process starts."""
  from catwarp.tasks import TASKS

  if task not in TASKS:
    p.error(f"--task {task!r} is no task; known tasks: {', '.join(TASKS)}")


def key(seed: int, budget: float) -> str:
  return f"seed{seed}_budget{budget:g}"


def load(path: pathlib.Path, header: dict) -> dict:
  """The table measured so far, if it was measured on the same device with the same task, world count
  and arguments (budgets measured on other cards are not comparable)."""
  if path.is_file():
    old = json.loads(path.read_text())
    same = all(old.get(k) == header[k] for k in ("device", "task", "nworld", "train_args", "suite"))
    if not same:
      raise SystemExit(f"time_to_walk: {path} holds a table of other settings or of another device; pass another --out")
    return old
  return {**header, "rows": {}}


def smallest_budgets(table: dict, seeds: list[int]) -> list[dict]:
  """Per seed (those asked for and those already in the table): the smallest measured budget that walked."""
  out = []
  for s in sorted(set(seeds) | {r["seed"] for r in table["rows"].values()}):
    rows = sorted((r for r in table["rows"].values() if r["seed"] == s), key=lambda r: r["budget_s"])
    walked = [r["budget_s"] for r in rows if r["walks"]]
    out.append(
      {
        "seed": s,
        "smallest_budget_s": min(walked) if walked else None,
        "measured_budgets_s": [r["budget_s"] for r in rows],
      }
    )
  return out


def worst_grid_errors(row: dict) -> tuple[float, float | None]:
  """The largest trial-mean v_xy and yaw-rate errors over the command grid (what the targets bound).
  On rough terrain (a row with `terrain`): the largest errors over the kinds at medium difficulty
  (the yaw rate None in rows measured before the terrain table had it)."""
  terrain = row.get("terrain")
  if terrain:
    medium = terrain["medium_level"]
    kinds = terrain["by_kind"].values()
    yaw = [k["yaw_rate_error"][medium] for k in kinds if "yaw_rate_error" in k]
    return max(k["v_xy_error"][medium] for k in kinds), max(yaw) if yaw else None
  names = {c.name for c in suite.GRID}  # rows written before the suite marked its grid cases
  cases = [c for c in row["cases"] if c.get("grid", c["name"] in names)]
  return max(c["v_xy_error"] for c in cases), max(c["yaw_rate_error"] for c in cases)


def targets_total(row: dict) -> int:
  return row.get("targets_total", len(TARGET_KEYS))  # rows measured before terrain tasks had 4


def plot(table: dict, out: pathlib.Path) -> None:
  """Left: suite targets met against the budget per seed (seeds drawn a little apart, so that equal
  results do not hide each other). Right: the worst grid errors against their limits."""
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  rows = list(table["rows"].values())
  seeds = sorted({r["seed"] for r in rows})
  fig, (ax, ax_err) = plt.subplots(1, 2, figsize=(11, 3.8))
  for i, s in enumerate(seeds):
    mine = sorted((r for r in rows if r["seed"] == s), key=lambda r: r["budget_s"])
    b = [r["budget_s"] for r in mine]
    off = 0.06 * (i - (len(seeds) - 1) / 2)
    ax.plot(b, [r["targets_met"] + off for r in mine], marker="o", label=f"seed {s}")
    v_xy, yaw = zip(*(worst_grid_errors(r) for r in mine))
    line = ax_err.plot(b, v_xy, marker="s", ls="--", label=f"seed {s} v_xy (m/s)")[0]
    if all(y is not None for y in yaw):
      ax_err.plot(b, yaw, marker="o", color=line.get_color(), label=f"seed {s} yaw rate (rad/s)")
  total = max(targets_total(r) for r in rows)
  ax.axhline(total, color="k", ls=":", lw=0.8)
  ax.set_ylabel(f"suite targets met (of {total})")
  ax.set_ylim(-0.2, total + 0.3)
  ax.set_title(f"time to walk, {table['task']} on {table['device']}", fontsize=9)
  lim = table["suite"]
  ax_err.axhline(lim["max_yaw_rate_error"], color="k", ls=":", lw=0.8)
  ax_err.axhline(lim["max_v_xy_error"], color="k", ls="--", lw=0.8)
  ax_err.set_ylabel("worst error over the command grid")
  ax_err.set_title("worst trial-mean errors (dotted: yaw-rate limit, dashed: v_xy limit)", fontsize=9)
  for a in (ax, ax_err):
    a.set_xlabel("training budget (s of wall time, warm-up apart)")
    a.grid(alpha=0.3)
    a.legend(fontsize=7)
  fig.tight_layout()
  fig.savefig(out, dpi=110)
  plt.close(fig)


CURVE_KEYS = ("elapsed_s", "track_lin", "fall_rate", "approx_kl", "clipfrac", "action_std", "lr")
TERRAIN_CURVE_KEYS = ("terrain_level",)
"""Kept besides CURVE_KEYS where the history has them: a terrain task's mean curriculum level."""


CURVE_POINTS = 500
"""Iterations a row's curve keeps at most: evenly strided, the last one always (a 600 s rough run
has about 2100, which at full precision made a row's JSON 0.4 MB; every figure of the row is
computed from the whole history before this)."""


def compact_curve(history: list[dict]) -> dict:
  """A row's `curve`: for every iteration of `history`, or every k-th one past CURVE_POINTS (and the
  last), CURVE_KEYS (None where an iteration lacks one) and TERRAIN_CURVE_KEYS where the last
  iteration has them, floats to 5 significant digits."""
  keys = CURVE_KEYS + tuple(k for k in TERRAIN_CURVE_KEYS if k in history[-1])
  stride = -(-len(history) // CURVE_POINTS)
  kept = history[::stride] if (len(history) - 1) % stride == 0 else history[::stride] + history[-1:]
  short = lambda x: float(f"{x:.5g}") if isinstance(x, float) else x  # noqa: E731
  return {k: [short(h.get(k)) for h in kept] for k in keys}


def plot_curves(table: dict, out: pathlib.Path) -> None:
  """Training curves of every measured run (the compact `curve` of each row), and the mean terrain
  level where a row has it."""
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  panels = ["track_lin", "approx_kl", "clipfrac", "action_std"]
  titles = ["lin. tracking term (training)", "approx KL per update", "clip fraction", "mean action std"]
  if any("terrain_level" in row["curve"] for row in table["rows"].values()):
    panels.append("terrain_level")
    titles.append("mean terrain level")
  fig, axes = plt.subplots(1, len(panels), figsize=(4.75 * len(panels), 3.8))
  for name, row in sorted(table["rows"].items()):
    c = row["curve"]
    for ax, k in zip(axes, panels):
      if k in c:
        ax.plot(c["elapsed_s"], c[k], label=name, lw=1)
  for ax, title in zip(axes, titles):
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("training wall time (s)")
    ax.grid(alpha=0.3)
  axes[1].set_yscale("log")
  axes[0].legend(fontsize=6)
  fig.tight_layout()
  fig.savefig(out, dpi=110)
  plt.close(fig)


def measure(args, train_args: list[str], seed: int, budget: float, runs: pathlib.Path) -> dict:
  """One fresh training process and the suite on its checkpoint: the table's row."""
  from catwarp.suite import evaluate_suite

  name = key(seed, budget)
  shutil.rmtree(runs / name, ignore_errors=True)
  cmd = [
    sys.executable, "-m", "catwarp.cli", "train", args.task, "--env.nworld", str(args.nworld),
    "--env.seed", str(seed), "--run.max-time-s", str(budget), "--run.max-iterations", "1000000",
    "--run.log-dir", str(runs), "--run.run-name", name, "--run.no-console",
  ] + (["--env.device", args.device] if args.device else []) + train_args  # fmt: skip
  t0 = time.perf_counter()
  proc = subprocess.run(cmd, capture_output=True, text=True)
  wall = time.perf_counter() - t0
  if proc.returncode != 0:
    raise SystemExit(
      f"time_to_walk: training {name} failed ({proc.returncode}): {proc.stderr.strip().splitlines()[-1:]}"
    )
  figures, history = summarize_run(runs / name, wall)
  cfg = suite_config(args)
  result = evaluate_suite(str(runs / name / "model.pt"), cfg, args.device)
  passed = result["passed"]
  targets = [k for k in passed if k != "walks"]  # the flat suite's TARGET_KEYS, or a terrain suite's own
  row = {
    "seed": seed,
    "budget_s": budget,
    **figures,
    "walks": passed["walks"],
    "targets_met": sum(bool(passed[k]) for k in targets),
    "targets_total": len(targets),
    "passed": passed,
    "cases": result["cases"],
    "terrain": result.get("terrain"),
    "suite_wall_s": result["wall_s"],
    "curve": compact_curve(history),
  }
  curriculum = curriculum_figures(history)  # per minute, each kind's state (a terrain task only)
  if curriculum:
    row["curriculum"] = curriculum
  return row


def suite_config(args):
  """The suite's config of these arguments: its sizes, and the command grid's range where given."""
  return train_eval_suite_config(
    args.suite_trials, args.protocol_trials, args.suite_duration_s, args.grid_lo, args.grid_hi
  )


def header_of(args, train_args: list[str]) -> dict:
  import dataclasses

  return {**environment_facts(), "task": args.task, "nworld": args.nworld, "train_args": train_args,
          "suite": dataclasses.asdict(suite_config(args))}  # fmt: skip


def to_measure(table: dict, seed: int, budgets: list[float], all_budgets: bool) -> list[float]:
  """The budgets of `seed` that a run of this script would still measure: from the smallest up,
  those not in the table, up to the first that walked (every one with all_budgets)."""
  todo = []
  for budget in sorted(budgets):
    row = table["rows"].get(key(seed, budget))
    if row is None:
      todo.append(budget)
    elif row["walks"] and not all_budgets:
      break
  return todo


def seed_parts(args, train_args: list[str], out: pathlib.Path) -> dict[str, list[str]]:
  """For --gpus: each seed with budgets still to measure as a job (name seedS -> argv), this script
  on that seed alone into OUT/parts/seedS, which starts from the seed's rows of OUT's table (so it
  stops where a serial run would). Validates and writes OUT's table first."""
  path = out / "time_to_walk.json"
  table = load(path, header_of(args, train_args))
  write_json(path, table)
  jobs = {}
  for seed in args.seeds:
    if not to_measure(table, seed, args.budgets, args.all_budgets):
      continue
    part = out / "parts" / f"seed{seed}"
    shutil.rmtree(part, ignore_errors=True)
    part.mkdir(parents=True)
    mine = {k: r for k, r in table["rows"].items() if r["seed"] == seed}
    write_json(part / "time_to_walk.json", {**table, "rows": mine, "seeds": smallest_budgets({"rows": mine}, [seed])})
    jobs[f"seed{seed}"] = [
      sys.executable, str(pathlib.Path(__file__).resolve()), "--task", args.task, "--seeds", str(seed),
      "--budgets", *(repr(b) for b in args.budgets), "--nworld", str(args.nworld),
      "--suite-trials", str(args.suite_trials), "--protocol-trials", str(args.protocol_trials),
      "--suite-duration-s", repr(args.suite_duration_s), "--out", str(part), "--gpus", "1",
    ] + (["--all-budgets"] if args.all_budgets else []) + (["--keep-checkpoints"] if args.keep_checkpoints else []) \
      + (["--device", args.device] if args.device else []) + grid_argv(args) + train_args  # fmt: skip
  return jobs


def grid_argv(args) -> list[str]:
  """--grid-lo and --grid-hi as this script's argv, where given (a --gpus seed's own process)."""
  out = []
  for side in ("lo", "hi"):
    values = getattr(args, f"grid_{side}")
    if values:
      out += [f"--grid-{side}", *map(repr, values)]
  return out


def merge_part(args, out: pathlib.Path, name: str, rc: int, failed: list[str], log: pathlib.Path) -> None:
  """A --gpus job's end: its rows into OUT's table (measured rows also when it failed later), its
  run folders into OUT/runs, the figures redrawn; a failure goes to `failed` with its last line."""
  part, path = out / "parts" / name, out / "time_to_walk.json"
  table = json.loads(path.read_text())
  if (part / "time_to_walk.json").is_file():
    table["rows"].update(json.loads((part / "time_to_walk.json").read_text())["rows"])
  move_runs(part, out / "runs")
  table["seeds"] = smallest_budgets(table, args.seeds)
  write_json(path, table)
  plot(table, out / "time_to_walk.png")
  plot_curves(table, out / "curves.png")
  if rc == 0:
    remove_part(part)
    print(f"time_to_walk: {name} done on its GPU", flush=True)
  else:
    failed.append(f"{name} (exit {rc}: {last_line(log)})")


def main(argv: list[str] | None = None) -> int:
  args, train_args = parse(argv)
  out = pathlib.Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  runs = out / "runs"
  header = header_of(args, train_args)
  path = out / "time_to_walk.json"
  if args.plot_only:
    table = json.loads(path.read_text())
    plot(table, out / "time_to_walk.png")
    plot_curves(table, out / "curves.png")
    return 0
  gpus = gpu_slots(args.gpus)
  if len(gpus) > 1:
    jobs, failed, logs = seed_parts(args, train_args, out), [], out / "logs"
    if len(jobs) == 1:  # one seed left: measured below, as without --gpus
      remove_part(out / "parts" / next(iter(jobs)))
    elif jobs:
      print(f"time_to_walk: seeds {', '.join(jobs)} over GPUs {','.join(gpus)}", flush=True)
      fan_out(jobs, gpus, logs, lambda name, rc: merge_part(args, out, name, rc, failed, logs / f"{name}.log"))
      if failed:
        raise SystemExit(f"time_to_walk: {len(failed)} seed(s) failed, the rest is in the table: " + "; ".join(failed))
  table = load(path, header)
  table.update(date=header["date"])
  for seed in args.seeds:
    for budget in to_measure(table, seed, args.budgets, args.all_budgets):
      k = key(seed, budget)
      row = measure(args, train_args, seed, budget, runs)
      table["rows"][k] = row
      table["seeds"] = smallest_budgets(table, args.seeds)
      write_json(path, table)
      plot(table, out / "time_to_walk.png")
      plot_curves(table, out / "curves.png")
      if not args.keep_checkpoints:
        for name in ("model.pt", "state.pt"):  # the policy, and the worlds kept for an exact resume
          (runs / k / name).unlink(missing_ok=True)
      s = row["stability"]
      paper = (row.get("terrain") or {}).get("paper_kinds")
      on_paper = f" (on the paper's kinds: walks={paper['passed']['walks']})" if paper else ""
      print(
        f"seed {seed} budget {budget:g} s: walks={row['walks']}{on_paper} targets {row['targets_met']}/{targets_total(row)} | "
        f"train {row['training_wall_s']:.0f} s, warm-up {row['warmup_s']:.0f} s, start-up {row['startup_s']:.0f} s | "
        f"{row['env_steps_per_s_mean']:.0f} env-steps/s | max drop {s['max_drop_after_reached']} kl {s['approx_kl_median']:.4f}",
        flush=True,
      )
      if row["walks"] and not args.all_budgets:
        break
  table["seeds"] = smallest_budgets(table, args.seeds)
  write_json(path, table)
  plot(table, out / "time_to_walk.png")
  for s in table["seeds"]:
    print(f"seed {s['seed']}: smallest budget that walks {s['smallest_budget_s']} (measured {s['measured_budgets_s']})")
  return 0


if __name__ == "__main__":
  sys.exit(main())
