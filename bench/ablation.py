"""The paper's ablation study (Sec. IV-E, V): g1-rough trained with none of its six learning features,
then with each one alone, over seeds.

  python bench/ablation.py --seeds 0 1 2 3 4 --budget-s 600 --out bench/results/ablation

The baseline (`BASELINE`) is the paper's: a fixed learning rate, no gradient or value-loss clipping,
every world kicked on one schedule, and a critic that sees the actor's noisy inputs and nothing
more. Each feature (`FEATURES`) changes only its own options: Bernoulli pushes, the privileged
critic of Table II, a noise-free critic, the adaptive or the linear learning rate, gradient clipping
at 1.0 and 0.5, value-loss clipping at 0.2 and 0.1 (the paper names 0.5 and 0.1 its stronger
clippings). Every run is a fresh `catwarp train g1-rough` process under the same wall-time budget,
then the rough-terrain suite on its checkpoint, whose protocol case is the paper's evaluation: 250
trials at 0.6 m/s on its four kinds at medium difficulty, each summing r_t (1 - delta_t) from the
reset to its fall or its end (`episode_return`).

OUT/ablation.json: device, versions, the options of every feature, one row per (feature, seed)
with the protocol's return, tracking term and falls, the suite's verdict and falls at medium
difficulty, and the training curve; `features` holds each feature's mean and standard deviation
over its seeds, the return also over the baseline's mean. The table is written after every run and
rows already in it are not measured again (an interrupted study resumes; other settings are
refused). OUT/ablation.md is the table, OUT/fig3.png the returns (Fig. 3), OUT/fig4.png the
training tracking term against training progress with the clearance and tilt ramp (Fig. 4).

--gpus N (or all) spreads the runs over the host's GPUs, one run per GPU at a time, each run its
own process of this script on one case (OUT/parts/CASE, its log in OUT/logs/CASE.log), merged into
the table as it ends: the study of 10 cases x 5 seeds at 600 s is 50 runs of about 11 minutes,
16 of them in a 25-minute lease of 8 GPUs. A failed run is reported at the end and the others go on.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import shutil
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from common import environment_facts, fan_out, gpu_slots, last_line, move_runs, remove_part, write_json  # noqa: E402
from train_eval import suite_config, summarize_run  # noqa: E402

TASK = "g1-rough"
BASELINE = (
  "--ppo.lr-schedule", "fixed", "--ppo.max-grad-norm", "None", "--ppo.value-clip", "None",
  "--pushes.mode", "schedule", "--observation.critic-noise", "--observation.no-privileged",
)  # fmt: skip
"""None of the six features (later options override these: the last occurrence wins)."""
FEATURES = {
  "baseline": (),
  "bernoulli_pushes": ("--pushes.mode", "bernoulli"),
  "privileged_critic": ("--observation.privileged",),
  "clean_critic": ("--observation.no-critic-noise",),
  "adaptive_lr": ("--ppo.lr-schedule", "adaptive"),
  "linear_lr": ("--ppo.lr-schedule", "linear"),
  "grad_clip_1.0": ("--ppo.max-grad-norm", "1.0"),
  "grad_clip_0.5": ("--ppo.max-grad-norm", "0.5"),
  "value_clip_0.2": ("--ppo.value-clip", "0.2"),
  "value_clip_0.1": ("--ppo.value-clip", "0.1"),
}
CURVE_KEYS = ("progress", "elapsed_s", "track_lin", "delta", "terrain_level", "fall_rate")
SUMMARY_KEYS = ("episode_return", "track_lin", "falls", "medium_falls")


def parse(argv: list[str] | None):
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--features", nargs="+", default=list(FEATURES), choices=list(FEATURES), metavar="NAME",
                 help=f"which cases to run (default all: {' '.join(FEATURES)})")  # fmt: skip
  p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
  p.add_argument("--budget-s", type=float, default=600.0, help="training wall time of every run (warm-up apart)")
  p.add_argument("--nworld", type=int, default=4096)
  p.add_argument("--suite-trials", type=int, default=64, help="trials of the kick case (tiles: SuiteConfig's)")
  p.add_argument("--protocol-trials", type=int, default=250)
  p.add_argument("--suite-duration-s", type=float, default=20.0)
  p.add_argument("--keep-checkpoints", action="store_true", help="keep every run's model.pt (else only the rows)")
  p.add_argument("--plot-only", action="store_true", help="only redraw OUT's table and PNGs (any machine)")
  p.add_argument("--out", default="bench/results/ablation")
  p.add_argument("--device", default=None)
  p.add_argument("--gpus", default="1", help="GPUs to spread the runs over, one run each at a time: N or all")
  args, train_args = p.parse_known_args(argv)
  if args.budget_s <= 0 or args.nworld < 1 or not args.seeds:
    p.error("--budget-s must be > 0, --nworld >= 1 and --seeds non-empty")
  return args, train_args


def options(feature: str, train_args: list[str]) -> list[str]:
  """The train options of one case: the baseline's, the feature's, then the user's extra ones."""
  return [*BASELINE, *FEATURES[feature], *train_args]


def row_key(feature: str, seed: int) -> str:
  return f"{feature}_seed{seed}"


def measure(args, train_args: list[str], feature: str, seed: int, runs: pathlib.Path) -> dict:
  """One fresh training process and the rough-terrain suite on its checkpoint: the table's row."""
  from catwarp.suite import PROTOCOL, evaluate_suite

  name = row_key(feature, seed)
  shutil.rmtree(runs / name, ignore_errors=True)
  cmd = [
    sys.executable, "-m", "catwarp.cli", "train", TASK, "--env.nworld", str(args.nworld), "--env.seed", str(seed),
    "--run.max-time-s", str(args.budget_s), "--run.max-iterations", "1000000", "--run.log-dir", str(runs),
    "--run.run-name", name, "--run.no-console",
  ] + (["--env.device", args.device] if args.device else []) + options(feature, train_args)  # fmt: skip
  t0 = time.perf_counter()
  proc = subprocess.run(cmd, capture_output=True, text=True)
  if proc.returncode != 0:
    raise SystemExit(f"ablation: training {name} failed ({proc.returncode}): {proc.stderr.strip().splitlines()[-1:]}")
  figures, history = summarize_run(runs / name, time.perf_counter() - t0)
  result = evaluate_suite(str(runs / name / "model.pt"), suite_config(args.suite_trials, args.protocol_trials,
                          args.suite_duration_s), args.device)  # fmt: skip
  protocol = next(c for c in result["cases"] if c["name"] == PROTOCOL.name)
  import torch

  cat = torch.load(runs / name / "model.pt", map_location="cpu", weights_only=False)["config"]["cat"]
  return {
    "feature": feature,
    "seed": seed,
    **figures,
    "episode_return": protocol["episode_return"],
    "track_lin": protocol["track_lin"],
    "falls": protocol["falls"],
    "medium_falls": result["terrain"]["medium_falls"],
    "walks": result["passed"]["walks"],
    "passed": result["passed"],
    "by_kind": result["terrain"]["by_kind"],
    "late_ramp": [cat["late_start"], cat["late_end"]],
    "curve": {k: [h.get(k) for h in history] for k in CURVE_KEYS},
  }


def mean_std(xs: list[float]) -> tuple[float, float]:
  return float(np.mean(xs)), float(np.std(xs))


def summarize(table: dict) -> dict:
  """Per feature (in FEATURES' order): the seeds measured and each summary figure's mean and
  standard deviation over them; `episode_return_vs_baseline` divides by the baseline's mean."""
  out = {}
  rows = list(table["rows"].values())
  for f in FEATURES:
    mine = [r for r in rows if r["feature"] == f]
    if mine:
      out[f] = {"seeds": [r["seed"] for r in mine], "walks": sum(r["walks"] for r in mine)}
      out[f].update({k: dict(zip(("mean", "std"), mean_std([r[k] for r in mine]))) for k in SUMMARY_KEYS})
  base = out.get("baseline", {}).get("episode_return", {}).get("mean")
  for s in out.values():
    r = s["episode_return"]
    s["episode_return_vs_baseline"] = (
      {"mean": r["mean"] / base, "std": r["std"] / abs(base)} if base else {"mean": None, "std": None}
    )
  return out


def markdown(table: dict) -> str:
  lines = [
    "| feature | seeds | protocol return | vs baseline | tracking term | protocol falls | falls at medium | walks |",
    "|---|---:|---:|---:|---:|---:|---:|---:|",
  ]
  for f, s in table["features"].items():
    rel = s["episode_return_vs_baseline"]
    ms = lambda d, fmt: f"{d['mean']:{fmt}} ± {d['std']:{fmt}}"  # noqa: E731
    lines.append(
      f"| {f} | {len(s['seeds'])} | {ms(s['episode_return'], '.1f')} | "
      f"{ms(rel, '.2f') if rel['mean'] is not None else '-'} | {ms(s['track_lin'], '.3f')} | "
      f"{ms(s['falls'], '.1%')} | {ms(s['medium_falls'], '.1%')} | {s['walks']}/{len(s['seeds'])} |"
    )
  return "\n".join(lines) + "\n"


def plot(table: dict, out: pathlib.Path) -> None:
  """fig3.png: each feature's protocol return over the baseline's mean (mean and std over seeds,
  each seed a dot). fig4.png: the training tracking term against training progress, mean and std
  over seeds per feature, with the clearance and tilt constraints' ramp as vertical lines."""
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  feats = table["features"]
  base = feats.get("baseline", {}).get("episode_return", {}).get("mean") or 1.0
  colors = dict(zip(FEATURES, plt.cm.tab10(np.linspace(0, 1, len(FEATURES)))))
  fig, ax = plt.subplots(figsize=(9, 3.8))
  for i, f in enumerate(feats):
    mine = [r["episode_return"] / base for r in table["rows"].values() if r["feature"] == f]
    ax.bar(i, np.mean(mine), yerr=np.std(mine), color=colors[f], alpha=0.8, capsize=3)
    ax.plot([i] * len(mine), mine, "k.", ms=4)
  ax.set_xticks(range(len(feats)), list(feats), rotation=30, ha="right", fontsize=8)
  ax.axhline(1.0, color="k", ls=":", lw=0.8)
  ax.set_ylabel("protocol return / baseline mean")
  trials = table["suite"][1]
  ax.set_title(f"{TASK}: {trials} trials at 0.6 m/s on the paper's kinds at medium difficulty ({table['device']})",
               fontsize=9)  # fmt: skip
  ax.grid(alpha=0.3, axis="y")
  fig.tight_layout()
  fig.savefig(out / "fig3.png", dpi=110)
  plt.close(fig)

  fig, ax = plt.subplots(figsize=(9, 4))
  grid = np.linspace(0, 1, 101)
  ramp = None
  for f in feats:
    curves = []
    for r in table["rows"].values():
      if r["feature"] == f:
        c = r["curve"]
        curves.append(np.interp(grid, np.asarray(c["progress"], float), np.asarray(c["track_lin"], float)))
        ramp = r["late_ramp"]
    m, s = np.mean(curves, 0), np.std(curves, 0)
    ax.plot(grid, m, color=colors[f], label=f, lw=1.2)
    ax.fill_between(grid, m - s, m + s, color=colors[f], alpha=0.15)
  for x in ramp or ():
    ax.axvline(x, color="k", ls="--", lw=0.8)
  ax.set_xlabel("training progress (share of the wall-time budget)")
  ax.set_ylabel("linear tracking term (training)")
  ax.set_title("dashed: start and end of the clearance and tilt constraints' ramp", fontsize=9)
  ax.grid(alpha=0.3)
  ax.legend(fontsize=7, ncol=2)
  fig.tight_layout()
  fig.savefig(out / "fig4.png", dpi=110)
  plt.close(fig)


def write(table: dict, path: pathlib.Path) -> None:
  table["features"] = summarize(table)
  write_json(path, table)
  (path.parent / "ablation.md").write_text(markdown(table))
  plot(table, path.parent)


def report(k: str, row: dict) -> None:
  print(f"{k}: return {row['episode_return']:.1f}, tracking {row['track_lin']:.3f}, falls {row['falls']:.1%}, "
        f"medium falls {row['medium_falls']:.1%}, walks={row['walks']}, {row['iterations']} iterations", flush=True)  # fmt: skip


def drop_checkpoints(run: pathlib.Path) -> None:
  for name in ("model.pt", "state.pt"):
    (run / name).unlink(missing_ok=True)


def case_argv(args, train_args: list[str], feature: str, seed: int, out: pathlib.Path) -> list[str]:
  """This script on one case into `out`, with this study's settings (a --gpus run's job)."""
  return [
    sys.executable, str(pathlib.Path(__file__).resolve()), "--features", feature, "--seeds", str(seed),
    "--budget-s", repr(args.budget_s), "--nworld", str(args.nworld), "--suite-trials", str(args.suite_trials),
    "--protocol-trials", str(args.protocol_trials), "--suite-duration-s", repr(args.suite_duration_s),
    "--out", str(out), "--gpus", "1",
  ] + (["--keep-checkpoints"] if args.keep_checkpoints else []) + (["--device", args.device] if args.device else []) + train_args  # fmt: skip


def measure_spread(args, train_args, pending, table, path, runs, gpus) -> list[str]:
  """Every pending (feature, seed) as its own process on one of `gpus`, each row merged into the
  table (and its run folder moved to runs/) as it ends. Returns the failures, one line each."""
  out, failed = path.parent, []
  jobs = {row_key(f, s): case_argv(args, train_args, f, s, out / "parts" / row_key(f, s)) for f, s in pending}

  def merge(k: str, rc: int) -> None:
    part = out / "parts" / k
    if rc != 0:
      failed.append(f"{k} (exit {rc}: {last_line(out / 'logs' / f'{k}.log')})")
      return
    row = json.loads((part / "ablation.json").read_text())["rows"][k]
    table["rows"][k] = row
    move_runs(part, runs)
    remove_part(part)
    write(table, path)
    report(k, row)

  print(f"ablation: {len(jobs)} runs over GPUs {','.join(gpus)}", flush=True)
  fan_out(jobs, gpus, out / "logs", merge)
  return failed


def main(argv: list[str] | None = None) -> int:
  args, train_args = parse(argv)
  out = pathlib.Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  path, runs = out / "ablation.json", out / "runs"
  if args.plot_only:
    write(json.loads(path.read_text()), path)
    return 0
  header = {
    **environment_facts(), "task": TASK, "nworld": args.nworld, "budget_s": args.budget_s, "train_args": train_args,
    "baseline": list(BASELINE), "feature_options": {f: list(o) for f, o in FEATURES.items()},
    "suite": [args.suite_trials, args.protocol_trials, args.suite_duration_s],
  }  # fmt: skip
  table = {**header, "rows": {}}
  if path.is_file():
    old = json.loads(path.read_text())
    same = ("device", "task", "nworld", "budget_s", "train_args", "baseline", "feature_options", "suite")
    if any(old.get(k) != header[k] for k in same):
      raise SystemExit(f"ablation: {path} holds a study of other settings or of another device; pass another --out")
    table = old
  # seed by seed, so that a study cut short has every feature at its first seeds
  pending = [(f, s) for s in args.seeds for f in args.features if row_key(f, s) not in table["rows"]]
  gpus = gpu_slots(args.gpus)
  failed = []
  if len(gpus) > 1 and len(pending) > 1:
    failed = measure_spread(args, train_args, pending, table, path, runs, gpus)
  else:
    for feature, seed in pending:
      k = row_key(feature, seed)
      row = measure(args, train_args, feature, seed, runs)
      table["rows"][k] = row
      write(table, path)
      if not args.keep_checkpoints:
        drop_checkpoints(runs / k)
      report(k, row)
  write(table, path)
  print(markdown(table), end="")
  if failed:
    raise SystemExit(f"ablation: {len(failed)} run(s) failed, the others are in the table: " + "; ".join(failed))
  return 0


if __name__ == "__main__":
  sys.exit(main())
