"""Train a task under a wall-time budget, evaluate it with the paper's protocol, write JSON and a PNG.

  python bench/train_eval.py --task g1-flat --max-time-s 780 --out bench/results/g1_flat

Writes OUT/summary.json (device, versions, nworld, env-steps/s, wall time, evaluation metrics per
constraint, pass/fail against the targets of the core issue), OUT/curve.png and OUT/model.pt.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import shutil
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from common import environment_facts, write_json  # noqa: E402

TARGETS = {"track_lin": 0.75, "falls": 0.02, "hard_violation_rate": 0.001, "soft_violation_rate": 0.02}


def plot_curve(history: list[dict], path: pathlib.Path) -> None:
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  t = [h["elapsed_s"] / 60 for h in history]
  fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
  axes[0].plot(t, [h["track_lin"] for h in history], label="lin. tracking term of r_vel")
  axes[0].plot(t, [h["reward"] for h in history], label="reward / step")
  axes[0].axhline(TARGETS["track_lin"], color="k", ls=":", lw=0.8)
  axes[1].plot(t, [h["delta"] for h in history], label="mean delta")
  axes[1].plot(t, [h["fall_rate"] * 50 for h in history], label="falls / s / world")
  axes[1].set_yscale("log")
  for key in [k for k in history[-1] if k.startswith("violation/")]:
    axes[2].plot(t, [max(h[key], 1e-5) for h in history], label=key[10:])
  axes[2].set_yscale("log")
  axes[2].set_title("violated elements per step", fontsize=9)
  for ax in axes:
    ax.set_xlabel("training wall time (min)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
  fig.tight_layout()
  fig.savefig(path, dpi=110)


def main() -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--task", default="g1-flat")
  p.add_argument("--nworld", type=int, default=4096)
  p.add_argument("--max-time-s", type=float, default=780.0)
  p.add_argument("--max-iterations", type=int, default=100000)
  p.add_argument("--trials", type=int, default=250)
  p.add_argument("--out", default="bench/results/g1_flat")
  p.add_argument("--device", default=None)
  args, extra = p.parse_known_args()

  from catwarp import cli
  from catwarp.evaluate import evaluate_checkpoint

  out = pathlib.Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  run_dir = out / "run"
  train_argv = [
    "train", "--task", args.task, "--env.nworld", str(args.nworld), "--run.max-time-s", str(args.max_time_s),
    "--run.max-iterations", str(args.max_iterations), "--run.log-dir", str(out), "--run.run-name", "run",
  ] + (["--env.device", args.device] if args.device else []) + extra  # fmt: skip
  t0 = time.perf_counter()
  code = cli.main(train_argv)
  if code != 0:
    return code
  train_wall = time.perf_counter() - t0

  import torch

  payload = torch.load(run_dir / "model.pt", map_location="cpu", weights_only=False)
  history = payload["history"]
  result = evaluate_checkpoint(str(run_dir / "model.pt"), trials=args.trials, device=args.device)
  metrics = dataclasses.asdict(result)
  passed = {
    "track_lin": metrics["track_lin"] >= TARGETS["track_lin"],
    "falls": metrics["falls"] <= TARGETS["falls"],
    "hard_violation_rate": metrics["hard_violation_rate"] <= TARGETS["hard_violation_rate"],
    "soft_violation_rate": metrics["soft_violation_rate"] <= TARGETS["soft_violation_rate"],
    "train_time": history[-1]["elapsed_s"] <= 15 * 60,
  }
  sps = [h["env_steps_per_s"] for h in history[5:]] or [history[-1]["env_steps_per_s"]]
  summary = {
    **environment_facts(),
    "task": args.task,
    "nworld": args.nworld,
    "iterations": len(history),
    "training_wall_s": history[-1]["elapsed_s"],
    "process_wall_s_incl_compile": train_wall,
    "env_steps_total": sum(payload["config"]["ppo"]["horizon"] * args.nworld for _ in history),
    "env_steps_per_s_mean": sum(sps) / len(sps),
    "update_share": sum(h["update_s"] for h in history) / sum(h["update_s"] + h["collect_s"] for h in history),
    "eval": metrics,
    "targets": TARGETS,
    "passed": passed,
    "final_train_row": history[-1],
  }
  write_json(out / "summary.json", summary)
  plot_curve(history, out / "curve.png")
  shutil.copy(run_dir / "model.pt", out / "model.pt")
  print({k: summary[k] for k in ("device", "iterations", "training_wall_s", "env_steps_per_s_mean")})
  print(metrics)
  print(passed)
  return 0


if __name__ == "__main__":
  sys.exit(main())
