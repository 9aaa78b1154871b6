"""`catwarp train --run.resume RUN`: the run's own settings, with only the options the command line
names taken from it.

A checkpoint stores every section of the `Train` command it was made with (the task's name, env,
cat, ppo, accel, run, gpus and the task's own sections such as velocity and robot). Resuming rebuilds them
from there, so that a plain
`--run.resume RUN` continues the same run, and then overrides only the fields named on the command
line (`--ppo.lr 1e-4`, `--run.max-iterations 3000`), which it reports in one line.
"""

from __future__ import annotations

import dataclasses
import os
import sys

from catwarp.config import accel_fields, ppo_fields

SECTIONS = ("env", "cat", "ppo", "accel", "run")
"""The sections every task's `Train` has; the task adds its own (TaskEntry.sections)."""
TOP_LEVEL = ("gpus",)


def named_options(argv: list[str]) -> set[str]:
  """The dotted field names an argv sets: '--ppo.lr' -> 'ppo.lr', '--run.no-console' -> 'run.console',
  '--gpus' -> 'gpus'."""
  out = set()
  for tok in argv:
    if not tok.startswith("--") or tok in ("--help",):
      continue
    parts = tok[2:].split("=", 1)[0].split(".")
    leaf = parts[-1].removeprefix("no-").replace("-", "_")
    out.add(".".join([p.replace("-", "_") for p in parts[:-1]] + [leaf]))
  return out


def _section(cls, stored: dict, current, named: set[str], prefix: str, dropped: list[str]):
  """`cls` from the stored fields, with those named on the command line taken from `current`."""
  fields = {f.name for f in dataclasses.fields(cls)}
  kept = {}
  if prefix == "ppo":
    stored = ppo_fields(stored)
  for k, v in stored.items():
    if k in fields:
      kept[k] = tuple(v) if isinstance(v, list) else v
    else:
      dropped.append(f"{prefix}.{k}")
  base = cls(**kept)
  return dataclasses.replace(base, **{f: getattr(current, f) for f in fields if f"{prefix}.{f}" in named})


def _progress(run: dict, iteration: int, elapsed_s: float) -> float | None:
  """Training progress (Runner.progress) at `iteration` and `elapsed_s` under the limits of `run`."""
  if not run.get("max_iterations"):
    return None
  p = iteration / run["max_iterations"]
  if run.get("max_time_s"):
    p = max(p, elapsed_s / run["max_time_s"])
  return max(float(run.get("progress_floor", 0.0)), min(1.0, p))


def resumed(args, argv: list[str]):
  """`args` (a cli.Train) for a resume: the checkpoint's settings, overridden where argv names an
  option. Raises ValueError when the run already reached its limits."""
  from catwarp.checkpoints import load_checkpoint

  payload = load_checkpoint(args.run.resume)
  if args.task_name != payload["task"]:
    raise ValueError(
      f"catwarp train {args.task_name} does not fit the resumed run, a {payload['task']} run "
      f"(catwarp train --run.resume RUN takes the run's own task)"
    )
  stored = dict(payload.get("config", {}))
  if "ppo" in stored:  # runs made before the accel section kept its switches in ppo
    stored["accel"] = accel_fields(stored)
  named = named_options(argv)
  if "run.init_actor" in named:
    raise ValueError(
      "--run.init-actor starts a new run from another run's actor; --run.resume continues a run with its own: give one"
    )
  dropped: list[str] = []

  def section(owner, name):
    current = getattr(owner, name)
    return _section(type(current), stored.get(name, {}), current, named, name, dropped) if name in stored else current

  parts = {name: section(args, name) for name in SECTIONS}
  parts["task"] = dataclasses.replace(args.task, **{name: section(args.task, name) for name in args.entry.sections()})
  for name in TOP_LEVEL:
    parts[name] = getattr(args, name) if name in named or name not in stored else stored[name]
  parts["run"] = dataclasses.replace(parts["run"], resume=args.run.resume)
  out = dataclasses.replace(args, **parts)
  run = out.run
  it, elapsed = int(payload["iteration"]), float(payload.get("elapsed_s", 0.0))
  if it >= run.max_iterations or (run.max_time_s is not None and elapsed >= run.max_time_s):
    limit = (
      f"--run.max-iterations {run.max_iterations}" if it >= run.max_iterations else f"--run.max-time-s {run.max_time_s}"
    )
    raise ValueError(
      f"{args.run.resume} already reached its limit ({limit}; it is at iteration {it}, {elapsed:.0f} s of training): "
      "raise --run.max-iterations or --run.max-time-s to continue it"
    )
  known = SECTIONS + TOP_LEVEL + args.entry.sections()
  overrides = sorted(n for n in named if n.split(".")[0] in known and n != "run.resume")
  shown = ", ".join(f"--{n.replace('_', '-')} {_get(out, n)!r}" for n in overrides) or "none"
  note = f"; stored options this version does not know, left out: {', '.join(dropped)}" if dropped else ""
  before, after = _progress(stored.get("run", {}), it, elapsed), _progress(dataclasses.asdict(run), it, elapsed)
  if before is not None and after < before - 1e-6:  # the curricula and late constraints follow progress
    note += (
      f"; the new limits move training progress back from {before:.2f} to {after:.2f} (curricula follow it; "
      "--run.progress-floor holds it)"
    )
  if os.environ.get("RANK", "0") == "0":  # once under torchrun
    print(
      f"catwarp: resuming {args.run.resume} at iteration {it} with its own settings; overridden: {shown}{note}",
      file=sys.stderr,
    )
  return out


def _get(args, dotted: str):
  obj = args.task if dotted.split(".")[0] in args.entry.sections() else args
  for part in dotted.split("."):
    obj = getattr(obj, part, None)
  return obj
