"""`catwarp runs`: the training runs under a log folder side by side, read from their files alone
(model.pt, run.json, and the evaluations `catwarp eval` wrote under LOG_DIR/eval/<run>/)."""

from __future__ import annotations

import hashlib
import json
import pathlib

import numpy as np

from catwarp.checkpoints import holds_run
from catwarp.provenance import describe

FIGURES = ("env_steps_per_s", "reward", "track_lin", "terrain_level")
"""The last iteration's figures a row shows (a task without one of them leaves it out)."""


def _evaluations(folder: pathlib.Path) -> dict[str, str]:
  """{file name: verdict} of every evaluation JSON in `folder`: a suite's 'walks' or the targets it missed,
  the protocol's falls and tracking, a box evaluation's success; 'unreadable' for a damaged file."""
  out = {}
  for path in sorted(folder.glob("*.json")):
    try:
      r = json.loads(path.read_text())
    except (OSError, ValueError):
      out[path.name] = "unreadable"
      continue
    if isinstance(r.get("passed"), dict) and "walks" in r["passed"]:  # a suite
      missed = [k for k, v in r["passed"].items() if k != "walks" and not v]
      out[path.name] = "walks" if r["passed"]["walks"] else f"does not walk ({', '.join(missed) or '?'} not met)"
    elif "success_rate" in r:
      out[path.name] = f"success {100 * r['success_rate']:.1f} %, falls {100 * r.get('falls', float('nan')):.1f} %"
      if "held_at_end" in r:  # a box evaluation since 2026-12-23: the trials that never let go
        out[path.name] += f", drops {100 * r['box_drops']:.1f} %, never let go {100 * r['held_at_end']:.1f} %"
    elif "falls" in r:
      track = r.get("metrics", {}).get("track_lin")
      out[path.name] = f"falls {100 * r['falls']:.1f} %" + (f", track {track:.3f}" if track is not None else "")
    else:
      out[path.name] = "?"
  return out


def run_row(folder: pathlib.Path, evals: pathlib.Path) -> dict:
  """What `catwarp runs` says of one run folder: its task and progress from model.pt (its records
  from run.json when the checkpoint has none yet), and its evaluations from evals/<folder name>."""
  import torch

  row: dict = {"run": folder.name, "path": str(folder)}
  ckpt = folder / "model.pt"
  try:
    payload = torch.load(ckpt, map_location="cpu", weights_only=False) if ckpt.is_file() else None
  except Exception as e:  # noqa: BLE001 - any damaged file is one row saying so, never the listing's end
    payload, row["error"] = None, f"model.pt cannot be read ({str(e).splitlines()[0][:60]})"
  records = None
  if payload is not None:
    last = (payload.get("history") or [{}])[-1]
    row.update(
      task=payload.get("task"),
      iteration=payload.get("iteration"),
      elapsed_s=payload.get("elapsed_s"),
      **{k: last[k] for k in FIGURES if k in last},
    )
    records = payload.get("provenance")
    if payload.get("init_actor"):  # --run.init-actor: where the actor started
      row["init_actor"] = payload["init_actor"]
  elif "error" not in row:
    row["error"] = "no checkpoint yet"
  if not records and (folder / "run.json").is_file():
    try:
      records = json.loads((folder / "run.json").read_text()).get("provenance")
    except (OSError, ValueError):
      records = None
  row["provenance"] = records
  row["evaluations"] = _evaluations(evals / folder.name)
  if payload is not None:
    row["seed"] = payload.get("config", {}).get("env", {}).get("seed")
    row["settings"] = settings_key(payload.get("config", {}))
  row["mtime"] = max((p.stat().st_mtime for p in folder.iterdir() if p.is_file()), default=folder.stat().st_mtime)
  return row


NOT_SETTINGS = {"env": ("seed",), "run": ("log_dir", "run_name", "resume", "overwrite", "console", "save_interval")}
"""What two seeds of one experiment may differ in: the seed, and where and how often the run writes."""


def settings_key(config: dict) -> str:
  """A short hash of a run's settings (its checkpoint's config) less NOT_SETTINGS: runs with the same
  key are seeds of one experiment."""
  kept = {k: dict(v) if isinstance(v, dict) else v for k, v in config.items()}
  for section, names in NOT_SETTINGS.items():
    for name in names:
      kept.get(section, {}).pop(name, None)
  return hashlib.sha1(json.dumps(kept, sort_keys=True, default=str).encode()).hexdigest()[:10]


def _spread(values: list[float]) -> dict:
  v = np.asarray(values, float)
  return {"mean": float(v.mean()), "std": float(v.std()), "min": float(v.min()), "max": float(v.max())}


def group_seeds(rows: list[dict]) -> list[dict]:
  """The runs of `list_runs` grouped by settings_key (runs without a checkpoint left out), each group
  with its seeds, the spread of the last iteration's tracking (the reward for a task without it) and,
  per suite file, how many of its runs walk: what a claim over seeds reports."""
  groups: dict[str, list[dict]] = {}
  for r in rows:
    if "settings" in r:
      groups.setdefault(r["settings"], []).append(r)
  out = []
  for key, runs in groups.items():
    figure = "track_lin" if all("track_lin" in r for r in runs) else "reward"
    values = [r[figure] for r in runs if figure in r]
    suites: dict[str, list[bool]] = {}
    for r in runs:
      for name, verdict in r["evaluations"].items():
        if verdict == "walks" or verdict.startswith("does not walk"):
          suites.setdefault(name, []).append(verdict == "walks")
    out.append({
      "settings": key, "task": runs[0]["task"], "runs": [r["run"] for r in runs], "seeds": [r["seed"] for r in runs],
      "iterations": [r["iteration"] for r in runs], "figure": figure, "spread": _spread(values) if values else None,
      "suites": {name: {"walk": sum(w), "of": len(w)} for name, w in suites.items()},
    })  # fmt: skip
  return out


def format_groups(groups: list[dict]) -> str:
  """A line per group of seeds, then its suites' counts indented below it."""
  if not groups:
    return "no runs"
  lines = []
  for g in groups:
    seeds = ", ".join(str(s) for s in g["seeds"])
    line = f"settings {g['settings']}  {g['task']:<12} {len(g['runs'])} run(s), seeds {seeds}"
    if g["spread"] is not None:
      sp = g["spread"]
      line += f"  {g['figure']} {sp['mean']:.3f} +- {sp['std']:.3f} ({sp['min']:.3f}-{sp['max']:.3f})"
    lines.append(line)
    lines.append(f"  runs: {', '.join(g['runs'])}")
    for name, n in g["suites"].items():
      lines.append(f"  {name}: {n['walk']} of {n['of']} walk")
  return "\n".join(lines)


def list_runs(log_dir: str | pathlib.Path) -> list[dict]:
  """Every run folder directly under `log_dir` (one that holds a config or a checkpoint), oldest
  first by its last file's time."""
  root = pathlib.Path(log_dir)
  if not root.is_dir():
    raise ValueError(f"--log-dir {root} is not a folder")
  folders = [d for d in root.iterdir() if d.is_dir() and holds_run(d)]
  return sorted((run_row(d, root / "eval") for d in folders), key=lambda r: r["mtime"])


def format_runs(rows: list[dict]) -> str:
  """The listing: a line per run (its figures, or why there are none), then its provenance and
  evaluations indented below it."""
  if not rows:
    return "no runs"
  width = max(len(r["run"]) for r in rows)
  lines = []
  for r in rows:
    if "task" not in r:
      lines.append(f"{r['run']:<{width}}  {r['error']}")
    else:
      head = f"{r['run']:<{width}}  {r['task']:<12} it. {r['iteration']:>6}  {r['elapsed_s'] or 0:8.1f} s"
      if "env_steps_per_s" in r:
        head += f"  {r['env_steps_per_s'] / 1e3:7.1f}k steps/s"
      if "track_lin" in r:
        head += f"  track {r['track_lin']:.3f}"
      elif "reward" in r:
        head += f"  reward {r['reward']:.3f}"
      if "terrain_level" in r:  # a terrain run: where its curriculum stands
        head += f"  level {r['terrain_level']:.2f}"
      lines.append(head)
    lines.append(f"{'':<{width}}  trained: {describe(r['provenance'])}")
    if r.get("init_actor"):
      a = r["init_actor"]
      lines.append(f"{'':<{width}}  actor from: {a['source']} (a {a['task']} run at iteration {a['iteration']})")
    for name, verdict in r["evaluations"].items():
      lines.append(f"{'':<{width}}  {name}: {verdict}")
  return "\n".join(lines)
