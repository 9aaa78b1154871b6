"""What a box-transport policy earns on its way to the target: Table III's terms by the box's
distance to the target, from a checkpoint's deterministic rollout of the nominal task (the
paper's targets and box).

  python bench/box_terms.py --checkpoint runs/g1-box-<stamp> --out bench/results/box_terms

A reward that steps down where the box comes within --box.at-target of the target makes the policy
stop short of it; this shows each term's mean in bands of that distance, with how often the policy
is there, how hard the hands press the box and how fast the base moves. `--task-options` rebuilds
the task's reward around the same policy (the terms do not change the motion): "--box.explore-at-target
paper" reads Table III's exploration term where the policy was trained without it. Writes
OUT/box_terms.json (device, versions, one row per band) and prints the table.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from common import environment_facts, write_json  # noqa: E402

TERMS = ("r_left", "r_right", "r_carry", "r_drop", "r_heading", "r_explore", "r_stand")  # r_stand: beyond the paper
EDGES = (0.15, 0.3, 0.6)  # band edges past --box.at-target, m


def _mean(x, mask) -> float | None:
  return float(x[mask].mean()) if mask.any() else None


def band_rows(distance, alive, columns: dict, force, speed, at_target: float) -> list[dict]:
  """One row per band of `distance` (T, N): the world-steps with `alive` there, their share, each
  of `columns` (name -> (T, N)) averaged, the hands' summed force and the base's speed."""
  import numpy as np

  edges = (0.0, at_target, *EDGES, np.inf)
  total = max(int(alive.sum()), 1)
  rows = []
  for lo, hi in zip(edges[:-1], edges[1:]):
    there = alive & (distance >= lo) & (distance < hi)
    n = int(there.sum())
    rows.append({
      "from_m": lo, "to_m": None if np.isinf(hi) else hi, "world_steps": n, "share": n / total,
      **{k: _mean(v, there) for k, v in columns.items()}, "hand_force_n": _mean(force, there),
      "base_speed_mps": _mean(speed, there),
    })  # fmt: skip
  return rows


def rollout(checkpoint: str, trials: int, seconds: float, device: str | None, task_options: str) -> dict:
  """The checkpoint's policy on `trials` worlds for `seconds` (each world's first episode only)."""
  import numpy as np
  import torch
  import warp as wp

  from catwarp.capabilities import Targeted
  from catwarp.evaluate import env_and_policy_from_checkpoint
  from catwarp.tasks.box_eval import BoxCase, case_config

  env, policy = env_and_policy_from_checkpoint(  # the nominal case's task: the paper's targets and box
    checkpoint,
    trials,
    device,
    episode_length_s=seconds + 1.0,
    edit=lambda cfg: case_config(cfg, BoxCase("nominal")),
    task_options=task_options,
  )
  task = env.task
  if not isinstance(task, Targeted):
    raise SystemExit(f"box_terms: --checkpoint {checkpoint} is a {task.name} policy, no box transport")
  cols = {m.name: j for j, m in enumerate(task.metrics)}
  env.set_progress(1.0)
  env.reset()
  obs, done, metrics = env.view("obs"), env.view("done"), env.view("metrics")
  qvel = wp.to_torch(env.d.qvel)
  steps = int(round(seconds / env.policy_dt))
  alive = np.ones(trials, bool)
  series = {k: [] for k in (*TERMS, "distance", "force", "speed", "alive")}
  with torch.no_grad():
    for _ in range(steps):
      env.step(policy.mu(obs))
      m = metrics.cpu().numpy()
      for k in TERMS:
        series[k].append(m[:, cols[k]].copy())
      series["distance"].append(np.linalg.norm(task.box_pos.numpy() - task.target_pos.numpy(), axis=1))
      series["force"].append(task.hand_force.numpy().sum(1))
      series["speed"].append(torch.linalg.vector_norm(qvel[:, :2], dim=1).cpu().numpy())
      alive &= ~done.cpu().numpy().astype(bool)  # the step that ended an episode is the next one's reset
      series["alive"].append(alive.copy())
  s = {k: np.stack(v) for k, v in series.items()}
  cfg = task.box_cfg
  rows = band_rows(s["distance"], s["alive"], {k: s[k] for k in TERMS}, s["force"], s["speed"], cfg.at_target)
  weights = {
    k: getattr(cfg, f"w_{w}") for k, w in zip(TERMS, ("hands", "hands", "carry", "drop", "heading", "explore", "stand"))
  }
  return {
    **environment_facts(), "checkpoint": str(checkpoint), "trials": trials, "seconds": seconds,
    "task_options": task_options, "at_target_m": cfg.at_target, "explore_at_target": cfg.explore_at_target,
    "weights": weights, "bands": rows,
  }  # fmt: skip


def table(result: dict) -> str:
  head = ["band (m)", "share", *(t.removeprefix("r_") for t in TERMS), "force N", "speed m/s"]
  lines = [" | ".join(head)]
  for r in result["bands"]:
    band = f"{r['from_m']:.3f}-" + ("" if r["to_m"] is None else f"{r['to_m']:.3f}")
    cells = [r[k] for k in (*TERMS, "hand_force_n", "base_speed_mps")]
    lines.append(" | ".join([band, f"{100 * r['share']:.1f} %", *("-" if c is None else f"{c:.3f}" for c in cells)]))
  return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--checkpoint", required=True)
  p.add_argument("--trials", type=int, default=16)
  p.add_argument("--seconds", type=float, default=10.0)
  p.add_argument(
    "--task-options", default="", help='catwarp train g1-box options, one string: "--box.explore-at-target paper"'
  )
  p.add_argument("--device", default=None)
  p.add_argument("--out", default="runs/bench/box_terms")
  args = p.parse_args(argv)
  if args.trials < 1 or args.seconds <= 0:
    p.error("--trials and --seconds must be > 0")
  result = rollout(args.checkpoint, args.trials, args.seconds, args.device, args.task_options)
  out = pathlib.Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  write_json(out / "box_terms.json", result)
  print(table(result))
  print(f"wrote {out / 'box_terms.json'}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
