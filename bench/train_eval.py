"""Train a task under a wall-time budget, evaluate it (the suite and the paper's protocol), write JSON and a PNG.

  python bench/train_eval.py --task g1-flat --max-time-s 240 --out bench/results/g1_flat

Writes OUT/summary.json (device, versions, nworld, env-steps/s, training and warm-up wall time, the
evaluation suite of catwarp/suite.py with the paper's protocol as one of its cases, the learning's
stability figures, pass/fail against the targets), OUT/curve.png and OUT/model.pt.
With --sample-memory-s S the training doubles as a soak (bench/soak.py's figures and verdicts in
summary.json's `soak`, OUT/soak.png): host RSS and device memory every S seconds while it trains.
"""

from __future__ import annotations

import argparse
import contextlib
import pathlib
import shutil
import sys
import threading
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from common import environment_facts, write_json  # noqa: E402

TARGETS = {"track_lin": 0.75, "falls": 0.02, "hard_violation_rate": 0.001, "soft_violation_rate": 0.02}
COLLAPSE_FROM = 0.7
"""Stability is judged once the training tracking term has reached this."""


def progress_metric(history: list[dict]) -> str:
  """The training figure a run is judged by: velocity tracking's term, or the box's being at the target."""
  return "track_lin" if "track_lin" in history[-1] else "box_at_target"


def stability(history: list[dict]) -> dict:
  """Figures of a training history: the largest fall of the tracking term (progress_metric) below
  its running best once it has reached COLLAPSE_FROM (a collapse: more than 0.1), and the PPO
  update's KL and clip fraction over the second half of the run (median and maximum)."""
  import numpy as np

  track = np.array([h[progress_metric(history)] for h in history])
  reached = np.flatnonzero(track >= COLLAPSE_FROM)
  drop = None
  if reached.size:
    tail = track[reached[0] :]
    drop = float(np.max(np.maximum.accumulate(tail) - tail))
  half = history[len(history) // 2 :]
  kl, clip = np.array([h["approx_kl"] for h in half]), np.array([h["clipfrac"] for h in half])
  return {
    "first_reached_s": float(history[reached[0]]["elapsed_s"]) if reached.size else None,
    "max_drop_after_reached": drop,
    "collapsed": drop is not None and drop > 0.1,
    "approx_kl_median": float(np.median(kl)), "approx_kl_max": float(kl.max()),
    "clipfrac_median": float(np.median(clip)), "clipfrac_max": float(clip.max()),
    "final_action_std": history[-1].get("action_std"), "final_lr": history[-1].get("lr"),
  }  # fmt: skip


def fault_figures(history: list[dict]) -> dict:
  """MuJoCo-Warp's faults over a whole run, from each iteration's rates: the iterations with any
  world-step whose contact or constraint buffers overflowed and the largest such share, the
  non-finite worlds reset in all, and the share of world-steps whose solver hit its iteration limit
  (mean over iterations and largest). A history from before a counter existed reads None there."""

  def values(key):
    return [h[key] for h in history if key in h]

  overflow, nonfinite, limit = values("overflow_rate"), values("nonfinite_worlds"), values("solver_limit_rate")
  return {
    "overflow_iterations": sum(1 for x in overflow if x > 0) if overflow else None,
    "overflow_rate_max": max(overflow) if overflow else None,
    "nonfinite_worlds": int(sum(nonfinite)) if nonfinite else None,
    "solver_limit_rate_mean": sum(limit) / len(limit) if limit else None,
    "solver_limit_rate_max": max(limit) if limit else None,
  }


CEILING_SHARE = 0.85
"""A kind counts as at the curriculum's ceiling from this share of curriculum_ceiling() on: worlds
that never promote (slow or standing commands) keep a solved kind's mean a little below it."""


def curriculum_ceiling(levels: int) -> float:
  """The mean level of a kind whose every episode promotes (kernels/curriculum.py): from the last
  level a world goes to a random one, so the levels' shares settle at k + 1 in proportion and the
  mean at 2 (levels - 1) / 3 (6.0 of 10 levels), not at the last level. A solved curriculum stops
  rising there."""
  return 2.0 * (levels - 1) / 3.0


def curriculum_figures(history: list[dict]) -> dict | None:
  """A terrain run's curriculum per minute of training time (elapsed_s): the mean level of all
  worlds and of each kind and `level_shares`, the share of the worlds on each level L0, L1, ...
  (means over the minute's iterations; where the history has terrain_share_L* columns), `rising` (each minute's mean level
  above the one before, from the second minute on: in the first, falling worlds are demoted),
  `largest_fall` (the largest drop from one minute to the next, from the second on) and each kind's
  mean level at the last iteration, lowest first. `ceiling` (curriculum_ceiling of the history's
  level count, None where the history has no terrain_share_L* columns) and `state_by_kind`, each
  kind's last minute: `ceiling` (its mean at CEILING_SHARE of the ceiling or above: solved),
  `rising` (more than 0.05 above the minute before) or `stalled`; `stalled` lists the stalled kinds,
  the ones that bound the run. None for a history without a terrain."""
  if "terrain_level" not in history[-1]:
    return None
  kinds = [k for k in history[-1] if k.startswith("terrain_level_")]
  by_minute: dict[int, list[dict]] = {}
  for h in history:
    by_minute.setdefault(int(h["elapsed_s"] // 60), []).append(h)
  shares = sorted(
    (k for k in history[-1] if k.startswith("terrain_share_L")), key=lambda k: int(k[len("terrain_share_L") :])
  )
  rows = [
    {
      "minute": m,
      "iterations": len(hs),
      **{k: sum(h[k] for h in hs) / len(hs) for k in ["terrain_level", *kinds]},
      **({"level_shares": [sum(h[k] for h in hs) / len(hs) for k in shares]} if shares else {}),
    }
    for m, hs in sorted(by_minute.items())
  ]
  levels = [r["terrain_level"] for r in rows[1:]]
  steps = [b - a for a, b in zip(levels, levels[1:])]
  final = sorted(((k[len("terrain_level_") :], history[-1][k]) for k in kinds), key=lambda kv: kv[1])
  nlevel = sum(1 for k in history[-1] if k.startswith("terrain_share_L"))
  ceiling = curriculum_ceiling(nlevel) if nlevel else None
  state = {}
  for k in kinds:
    last = rows[-1][k]
    before = rows[-2][k] if len(rows) > 2 else None  # the first minute demotes: no rise over it
    rising = before is not None and last - before > 0.05
    solved = ceiling is not None and last >= CEILING_SHARE * ceiling
    state[k[len("terrain_level_") :]] = "ceiling" if solved else "rising" if rising else "stalled"
  return {
    "per_minute": rows,
    "rising": bool(steps) and min(steps) > 0,
    "largest_fall": max([0.0] + [-s for s in steps]),
    "final_by_kind": dict(final),
    "ceiling": ceiling,
    "state_by_kind": {k: state[k] for k, _ in final},
    "stalled": [k for k, _ in final if state[k] == "stalled"],
  }


def plot_curve(history: list[dict], path: pathlib.Path) -> None:
  """Tracking and reward, delta and falls, violations, the update; with a terrain, a fifth panel of
  the share of worlds on each level (stacked) and their mean level over time, and a sixth of each
  kind's mean level where the history has them."""
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  t = [h["elapsed_s"] / 60 for h in history]
  shares = sorted((k for k in history[-1] if k.startswith("terrain_share_L")), key=lambda k: int(k[15:]))
  kinds = [k for k in history[-1] if k.startswith("terrain_level_")]  # each kind's mean level
  panels = 4 + bool(shares) + bool(kinds)
  fig, axes = plt.subplots(1, panels, figsize=(18 + 4.5 * (panels - 4), 3.8))
  key = progress_metric(history)
  axes[0].plot(t, [h[key] for h in history], label={"track_lin": "lin. tracking term of r_vel"}.get(key, key))
  axes[0].plot(t, [h["reward"] for h in history], label="reward / step")
  axes[0].axhline(TARGETS["track_lin"], color="k", ls=":", lw=0.8)
  axes[1].plot(t, [h["delta"] for h in history], label="mean delta")
  axes[1].plot(t, [h["fall_rate"] * 50 for h in history], label="falls / s / world")
  axes[1].set_yscale("log")
  for key in [k for k in history[-1] if k.startswith("violation/")]:
    axes[2].plot(t, [max(h[key], 1e-5) for h in history], label=key[10:])
  axes[2].set_yscale("log")
  axes[2].set_title("violated elements per step", fontsize=9)
  for key in ("approx_kl", "clipfrac", "action_std", "lr"):
    if key in history[-1]:
      axes[3].plot(t, [max(h[key], 1e-6) for h in history], label=key)
  axes[3].set_yscale("log")
  axes[3].set_title("PPO update", fontsize=9)
  if shares:
    axes[4].stackplot(t, *[[h[k] for h in history] for k in shares], labels=[k[14:] for k in shares], alpha=0.8)
    level = axes[4].twinx()
    level.plot(t, [h["terrain_level"] for h in history], color="k", lw=1.2)
    level.set_ylabel("mean level", fontsize=8)
    axes[4].set_ylim(0, 1)
    axes[4].set_title("worlds per terrain level (mean: black)", fontsize=9)
  if kinds:
    axes[5].plot(t, [h["terrain_level"] for h in history], color="k", lw=1.2, label="all")
    for k in kinds:
      axes[5].plot(t, [h[k] for h in history], lw=1.0, label=k[14:])
    axes[5].set_title("mean terrain level per kind", fontsize=9)
  for ax in axes:
    ax.set_xlabel("training wall time (min)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
  fig.tight_layout()
  fig.savefig(path, dpi=110)


def summarize_run(run_dir: pathlib.Path, process_wall_s: float, resumed: dict | None = None) -> tuple[dict, list[dict]]:
  """(figures of the finished training run in run_dir, its history). resumed: resume_point() of the
  checkpoint this process went on from (None: a run from scratch); the start-up is this process's,
  so the training and bookkeeping that the checkpoint had done before are not this process's."""
  import torch

  payload = torch.load(run_dir / "model.pt", map_location="cpu", weights_only=False)
  before = resumed or {"elapsed_s": 0.0, "bookkeeping_s": 0.0, "warmup_s": 0.0}
  trained_here = float(payload["elapsed_s"]) - before["elapsed_s"]
  kept_here = float(payload.get("bookkeeping_s", 0.0)) - before["bookkeeping_s"]
  history = payload["history"]
  nworld = payload["config"]["env"]["nworld"] * payload["config"].get("gpus", 1)
  sps = [h["env_steps_per_s"] for h in history[5:]] or [history[-1]["env_steps_per_s"]]
  figures = {
    "iterations": len(history),
    "training_wall_s": float(payload["elapsed_s"]),
    "warmup_s": float(payload.get("warmup_s", 0.0)) - before["warmup_s"],  # this process's
    "process_wall_s": process_wall_s,
    # the time between iterations (logging, the periodic checkpoints): neither training nor start-up
    "bookkeeping_s": float(payload.get("bookkeeping_s", 0.0)),
    # everything else a user waits for besides training: imports, model build, Warp compilation,
    # graph capture, the warm-up iterations (compilation) and the final checkpoint (runs before
    # 2026-12-21 20:00 counted the bookkeeping in it as well: their checkpoints lack it)
    "startup_s": process_wall_s - trained_here - kept_here,
    # {iteration, elapsed_s, bookkeeping_s, warmup_s} of the checkpoint this process resumed (None: from scratch)
    "resumed_at": resumed,
    # of which: imports, env construction (model build, Warp modules, mujoco_warp's data, the env
    # step's graph) and the runner (networks, optimiser); the rest is warm-up, the final save and exit
    "startup_stages_s": payload.get("startup", {}),
    # runner_s split: the networks, the update's set-up, a resumed checkpoint, the rollout storage
    "runner_stages_s": payload.get("runner_stages", {}),
    # ppo_s split: the first tensor on the device, the optimiser, the torch.compile wrappers
    "ppo_stages_s": payload.get("ppo_stages", {}),
    "env_steps_total": len(history) * payload["config"]["ppo"]["horizon"] * nworld,
    "env_steps_per_s_mean": sum(sps) / len(sps),
    "update_share": sum(h["update_s"] for h in history) / sum(h["update_s"] + h["collect_s"] for h in history),
    "stability": stability(history),
    "faults": fault_figures(history),
    # --run.init-actor: the run fine-tuned another run's actor ({source, task, iteration}), else None
    "init_actor": payload.get("init_actor"),
  }
  return figures, history


class MemorySampler:
  """Samples this process's host RSS and device memory every interval_s seconds on a thread, as
  bench/soak.py does for a child process: .samples is a list of {t_s, rss_mib, gpu_mib} (t_s from
  the sampler's start), .ended_s the time it was stopped."""

  def __init__(self, interval_s: float):
    import os

    from soak import gpu_mib, host_rss_mib

    self.interval_s, self.samples, self._stop = interval_s, [], threading.Event()
    self._read = lambda: (host_rss_mib(os.getpid()), gpu_mib(os.getpid()))
    self._t0 = time.perf_counter()
    self._thread = threading.Thread(target=self._run, daemon=True)

  def _run(self) -> None:
    while True:
      rss, gpu = self._read()
      self.samples.append({"t_s": time.perf_counter() - self._t0, "rss_mib": rss, "gpu_mib": gpu})
      if self._stop.wait(self.interval_s):
        return

  def __enter__(self):
    self._thread.start()
    return self

  def __exit__(self, *exc) -> None:
    self.ended_s = time.perf_counter() - self._t0
    self._stop.set()
    self._thread.join()


def soak_figures(
  sampler: MemorySampler,
  history: list[dict],
  training_s: float,
  task: str,
  nworld: int,
  out,
  resumed: dict | None = None,
) -> dict:
  """bench/soak.py's per-minute throughput and verdicts (its default thresholds) and OUT/soak.png.
  Each sample's t_s is made this process's training time (negative during start-up and
  compilation: the training ended when the sampler stopped, training_s - resumed_s after it began),
  so that the settling minutes the verdicts leave out are the training's first ones, not the
  start-up's. A run resumed (resumed: resume_point(), None from scratch) is judged on what this
  process trained, the iterations after the checkpoint's (those before it ran in another process,
  maybe on another machine), on the same clock."""
  from soak import parse, per_minute, plot, verdicts

  resumed_s, first = (resumed["elapsed_s"], resumed["iteration"]) if resumed else (0.0, 0)
  start = sampler.ended_s - (training_s - resumed_s)
  samples = [{**x, "process_t_s": x["t_s"], "t_s": x["t_s"] - start} for x in sampler.samples]
  here = [{**h, "elapsed_s": h["elapsed_s"] - resumed_s} for h in history[first:]]
  minutes = per_minute(here)
  result = {"task": task, "nworld": nworld, "samples": samples, "throughput_per_minute": minutes}
  result["sample_clock"] = "this process's training time (< 0: start-up)"
  result["resumed_at_s"] = resumed_s
  result["verdicts"] = verdicts(samples, minutes, parse([])[0])
  plot({**result, "device": environment_facts()["device"]}, out / "soak.png")
  return result


def suite_config(trials: int, protocol_trials: int, duration_s: float, grid_lo=None, grid_hi=None):
  """The suite's config with these sizes, and the command grid of the range grid_lo, grid_hi where
  given (else the task's own); a trial shorter than the defaults' times settles and is pushed
  halfway through (the CPU tests' short runs)."""
  from catwarp.suite import SuiteConfig

  cfg = SuiteConfig(trials=trials, protocol_trials=protocol_trials, duration_s=duration_s)
  cfg.push_time_s = min(cfg.push_time_s, duration_s / 2)
  cfg.settle_s = min(cfg.settle_s, duration_s / 2)
  cfg.grid_lo = tuple(grid_lo) if grid_lo else None
  cfg.grid_hi = tuple(grid_hi) if grid_hi else None
  return cfg


def add_grid_options(p) -> None:
  """--grid-lo and --grid-hi on an argparse parser: the suite's command grid of another range."""
  help_lo = "the suite's command grid from these lower ends (with --grid-hi) instead of the task's range"
  p.add_argument("--grid-lo", type=float, nargs=3, default=None, metavar=("VX", "VY", "WZ"), help=help_lo)
  p.add_argument("--grid-hi", type=float, nargs=3, default=None, metavar=("VX", "VY", "WZ"))


def check_grid_options(p, cfg, task: str) -> None:
  """The suite config's validation as a parser error naming --grid-lo/--grid-hi; with a grid, also
  whether `task`'s suite has a command grid (the terrain suite has none), before any training."""
  from catwarp.capabilities import HasSuite
  from catwarp.tasks import make_task

  try:
    cfg.validate()
    if cfg.grid_lo is not None:
      built = make_task(task)
      if not isinstance(built, HasSuite):
        raise ValueError(f"--suite-config.grid-lo: task {task} has no evaluation suite with a command grid")
      built.suite_worlds(cfg)  # the terrain suite refuses a grid
  except ValueError as e:
    p.error(str(e).replace("--suite-config.grid-", "--grid-"))


def is_box_transport(task: str) -> bool:
  from catwarp.capabilities import Targeted
  from catwarp.tasks import make_task

  return isinstance(make_task(task), Targeted)


def train_time_limit_s(task: str) -> float:
  """The training wall time a summary's `train_time` holds the run to: the issues' goals, 30
  minutes for box transport and 15 for the velocity tasks."""
  return (30 if is_box_transport(task) else 15) * 60.0


def finish_box(args, extra: list[str], out: pathlib.Path, run_dir: pathlib.Path, figures: dict, history: list) -> int:
  """A box transport's summary: bench/box_eval.py's cases (the nominal one with --trials trials, the
  others --suite-trials, each --suite-duration-s long), curves, the checkpoint."""
  import box_eval

  ckpt = str(run_dir / "model.pt")
  argv = ["--checkpoint", ckpt, "--trials", str(args.trials), "--sweep-trials", str(args.suite_trials),
          "--duration-s", str(args.suite_duration_s)] + (["--device", args.device] if args.device else [])  # fmt: skip
  result = box_eval.evaluate_all(ckpt, box_eval.parser().parse_args(argv))
  passed = {**result["passed"], "train_time": figures["training_wall_s"] <= train_time_limit_s(args.task)}
  summary = {**environment_facts(), "task": args.task, "nworld": args.nworld, "train_args": extra, **figures,
             "box_eval": result, "passed": passed, "final_train_row": history[-1]}  # fmt: skip
  write_json(out / "summary.json", summary)
  plot_curve(history, out / "curve.png")
  box_eval.plot(result["cases"], out / "box_paths.png")
  box_eval.plot_trace(result["cases"], out / "box_trace.png")
  shutil.copy(run_dir / "model.pt", out / "model.pt")
  print(passed)
  return 0


def finish_unevaluated(args, extra: list[str], out: pathlib.Path, run_dir: pathlib.Path, figures: dict,
                       history: list) -> int:  # fmt: skip
  """--no-eval's summary: the training's figures and its time target, curves, the checkpoint; no
  suite (`evaluated: false`), so no verdict on the policy."""
  summary = {**environment_facts(), "task": args.task, "nworld": args.nworld, "train_args": extra, **figures,
             "evaluated": False, "passed": {"train_time": figures["training_wall_s"] <= train_time_limit_s(args.task)},
             "final_train_row": history[-1]}  # fmt: skip
  write_json(out / "summary.json", summary)
  plot_curve(history, out / "curve.png")
  shutil.copy(run_dir / "model.pt", out / "model.pt")
  print(f"train_eval: --no-eval: trained {figures['iterations']} iterations in {figures['training_wall_s']:.0f} s; "
        f"evaluate {out / 'model.pt'} elsewhere", flush=True)  # fmt: skip
  return 0


def _resumed_checkpoint(extra: list[str]) -> tuple[pathlib.Path, dict] | None:
  """(path, payload) of the checkpoint that `--run.resume PATH` among the training options names
  (PATH or PATH/model.pt), None without one or where it is not a file (the training names that)."""
  import torch

  if "--run.resume" not in extra[:-1]:
    return None
  path = pathlib.Path(extra[extra.index("--run.resume") + 1])
  ckpt = path / "model.pt" if path.is_dir() else path
  if not ckpt.is_file():
    return None
  return ckpt, torch.load(ckpt, map_location="cpu", weights_only=False)


def finished_resume(extra: list[str], max_time_s: float, max_iterations: int) -> pathlib.Path | None:
  """The checkpoint that `--run.resume PATH` among the training options names, when it has trained
  max_time_s or max_iterations already (a lease taken back during the suite left it): it is then
  evaluated without training, which `catwarp train` would refuse. None otherwise."""
  found = _resumed_checkpoint(extra)
  if found is None:
    return None
  ckpt, payload = found
  done = int(payload["iteration"]) >= max_iterations or float(payload.get("elapsed_s", 0.0)) >= max_time_s
  return ckpt if done else None


def resume_point(extra: list[str]) -> dict | None:
  """{iteration, elapsed_s, bookkeeping_s, warmup_s} of the checkpoint that `--run.resume` names: where this
  process goes on with a run that an earlier one (a lease taken back) trained part of; None without."""
  found = _resumed_checkpoint(extra)
  if found is None:
    return None
  payload = found[1]
  return {
    "iteration": int(payload["iteration"]),
    "elapsed_s": float(payload.get("elapsed_s", 0.0)),
    "bookkeeping_s": float(payload.get("bookkeeping_s", 0.0)),
    "warmup_s": float(payload.get("warmup_s", 0.0)),
  }


def main() -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--task", default="g1-flat")
  p.add_argument("--nworld", type=int, default=4096)
  p.add_argument("--max-time-s", type=float, default=240.0)
  p.add_argument("--max-iterations", type=int, default=100000)
  p.add_argument("--trials", type=int, default=250, help="trials of the paper's protocol")
  p.add_argument("--suite-trials", type=int, default=64, help="trials per case of the suite's grid and pushes")
  p.add_argument("--suite-duration-s", type=float, default=20.0)
  p.add_argument("--out", default="bench/results/g1_flat")
  p.add_argument("--device", default=None)
  p.add_argument("--sample-memory-s", type=float, default=0.0, help="a soak's memory samples every S s (0: none)")
  p.add_argument(
    "--no-eval", action="store_true",
    help="train, then write the summary, the curves and the checkpoint without the suite (or the box cases): "
    "on a short lease the device time goes to training, and the evaluation runs elsewhere on model.pt",
  )  # fmt: skip
  add_grid_options(p)
  args, extra = p.parse_known_args()
  if args.sample_memory_s < 0:
    p.error("--sample-memory-s must be >= 0")
  suite_cfg = suite_config(args.suite_trials, args.trials, args.suite_duration_s, args.grid_lo, args.grid_hi)
  check_grid_options(p, suite_cfg, args.task)  # before the training, not after it

  import catwarp
  from catwarp import cli
  from catwarp.suite import evaluate_suite, format_table

  out = pathlib.Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  run_dir = out / "run"
  train_argv = [
    "train", args.task, "--env.nworld", str(args.nworld), "--run.max-time-s", str(args.max_time_s),
    "--run.max-iterations", str(args.max_iterations), "--run.log-dir", str(out), "--run.run-name", "run",
    "--run.overwrite",  # a bench measures afresh into its OUT
  ] + (["--env.device", args.device] if args.device else []) + extra  # fmt: skip
  done = finished_resume(extra, args.max_time_s, args.max_iterations)
  resumed = None if done else resume_point(extra)
  sampler = MemorySampler(args.sample_memory_s) if args.sample_memory_s and not done else None
  if done:
    print(f"train_eval: {done} has trained its budget already; evaluating it without training", flush=True)
    run_dir.mkdir(parents=True, exist_ok=True)
    shutil.copy(done, run_dir / "model.pt")
  else:
    with sampler or contextlib.nullcontext():
      code = cli.main(train_argv)
    if code != 0:
      return code
  # from catwarp's first import, as a `catwarp train` process would count its start-up (its imports included)
  figures, history = summarize_run(run_dir, time.perf_counter() - catwarp.STARTED, resumed)
  if done:  # this process trained nothing: no start-up of its own to report
    figures.update(startup_s=None, evaluated_only=str(done))
  if sampler:
    figures["soak"] = soak_figures(sampler, history, figures["training_wall_s"], args.task, args.nworld, out, resumed)
  curriculum = curriculum_figures(history)
  if curriculum:
    figures["curriculum"] = curriculum
  if args.no_eval:
    return finish_unevaluated(args, extra, out, run_dir, figures, history)
  if is_box_transport(args.task):  # its own evaluation: success rate, sizes, a long transport, waypoints
    return finish_box(args, extra, out, run_dir, figures, history)
  result = evaluate_suite(str(run_dir / "model.pt"), suite_cfg, args.device)
  proto = next(r for r in result["cases"] if r["name"] == "paper protocol")
  passed = {
    "track_lin": proto["track_lin"] >= TARGETS["track_lin"],
    "falls": proto["falls"] <= TARGETS["falls"],
    "hard_violation_rate": proto["hard_violation_rate"] <= TARGETS["hard_violation_rate"],
    "soft_violation_rate": proto["soft_violation_rate"] <= TARGETS["soft_violation_rate"],
    "train_time": figures["training_wall_s"] <= train_time_limit_s(args.task),
    "suite_walks": result["passed"]["walks"],
  }
  summary = {
    **environment_facts(),
    "task": args.task,
    "nworld": args.nworld,
    "train_args": extra,
    **figures,
    "protocol": proto,
    "suite": result,
    "targets": TARGETS,
    "passed": passed,
    "final_train_row": history[-1],
  }
  write_json(out / "summary.json", summary)
  plot_curve(history, out / "curve.png")
  shutil.copy(run_dir / "model.pt", out / "model.pt")
  print(
    {
      k: summary.get(k)
      for k in ("device", "iterations", "training_wall_s", "startup_s", "bookkeeping_s", "env_steps_per_s_mean")
    }
  )
  print(format_table(result))
  if curriculum:
    levels = ", ".join(f"{r['terrain_level']:.2f}" for r in curriculum["per_minute"])
    state = curriculum["state_by_kind"]
    kinds = ", ".join(f"{k} {v:.2f} ({state[k]})" for k, v in curriculum["final_by_kind"].items())
    ceiling = f"; the ceiling {curriculum['ceiling']:.2f}" if curriculum["ceiling"] is not None else ""
    print(f"curriculum: mean level per minute {levels} ({'rising' if curriculum['rising'] else 'not rising'}{ceiling}); "
          f"at the end, per kind: {kinds}")  # fmt: skip
  print(passed)
  return 0


if __name__ == "__main__":
  sys.exit(main())
