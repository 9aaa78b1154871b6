"""What a training run says while it runs: one console line per iteration (with a legend once) and
the same figures as TensorBoard scalars. A log folder that fails (full, read-only) is one warning;
training goes on and the checkpoint keeps the history."""

from __future__ import annotations

import json
import math
import pathlib
import sys


class TrainLog:
  """The console (with `console`) and TensorBoard (with `tensorboard`) of one run; `task` gives the
  constraint terms and metrics the lines name."""

  def __init__(self, folder: pathlib.Path, task, console: bool, tensorboard: bool):
    self.folder, self.task, self.console = folder, task, console
    self.writer = None
    self.lines = 0
    if tensorboard:
      self._guard(self._open)

  def _open(self) -> None:
    from torch.utils.tensorboard import SummaryWriter

    self.writer = SummaryWriter(str(self.folder))

  def _guard(self, fn, *args) -> None:
    """Runs a TensorBoard call; its first failure turns TensorBoard off with one warning."""
    try:
      fn(*args)
    except Exception as e:  # noqa: BLE001 - any failure of the event writer (full disk, read-only folder)
      self.writer = None
      print(
        f"catwarp: warning: TensorBoard logging in {self.folder} stopped ({getattr(e, 'strerror', None) or e}); "
        "training goes on, the checkpoint keeps every iteration's figures",
        file=sys.stderr,
        flush=True,
      )

  def _scalars(self, row: dict, iteration: int) -> None:
    for k, val in row.items():
      if k != "iteration":
        self.writer.add_scalar(k if "/" in k else f"train/{k}", val, iteration)

  def describe(self, config: dict, record: dict, iteration: int) -> None:
    """The run's settings and this process's provenance record (catwarp/provenance.py) as
    TensorBoard text ('run/config', 'run/provenance'), at the iteration this process starts from."""
    if self.writer is not None:
      for tag, value in (("run/config", config), ("run/provenance", record)):
        text = "```\n" + json.dumps(value, indent=2, default=str) + "\n```"
        self._guard(self.writer.add_text, tag, text, iteration)

  def write(self, row: dict, iteration: int) -> None:
    """One iteration's figures (a Runner history row)."""
    if self.writer is not None:
      self._guard(self._scalars, row, iteration)
    if self.console:
      self.lines += 1
      if self.lines == 1:
        print(legend(self.task), flush=True)
      print(line(self.task, row, iteration), flush=True)

  def close(self) -> None:
    if self.writer is not None:
      self._guard(self.writer.close)
      self.writer = None


def legend(task) -> str:
  """What the short names and figures of the iteration lines mean."""
  terms = [t.name for t in task.layout.terms]
  metrics = "".join(f"{m.label} {m.doc}, " for m in task.metrics if m.console)
  return (
    f"legend: r reward per step, {metrics}delta mean CaT delta, "
    "ep mean episode length (- before any episode ended); violated constraint elements per 100 "
    "world-steps (several elements per constraint, so over 100 is possible): "
    + ", ".join(f"{_abbrev(t)} {t}" for t in terms)
    + "; shown only when not zero: MuJoCo-Warp's world-steps with overflowed contact/constraint "
    "buffers (ended like falls) and with its solver at its iteration limit, in %"
  )


def line(task, row: dict, iteration: int) -> str:
  """The console line of one iteration."""
  viol = " ".join(f"{_abbrev(k[10:])}={100 * v:.1f}" for k, v in row.items() if k.startswith("violation/"))
  figures = " ".join(f"{m.label} {row[m.name]:.3f}" for m in task.metrics if m.console)
  parts = [f"it {iteration:5d}", f"{row['env_steps_per_s']:9.0f} steps/s", f"r {row['reward']:.3f}", figures,
           f"delta {row['delta']:.3f}", f"ep {_seconds(row['episode_length_s'])}", f"viol/100 {viol}"]  # fmt: skip
  return " | ".join(p for p in parts if p) + _mjw_flags(row)


def _seconds(x: float) -> str:
  """An episode length for the console: '-' before any episode has ended."""
  return f"{x:.1f}s" if math.isfinite(x) else "-"


def _mjw_flags(row: dict) -> str:
  """The iteration line's tail of faults, each shown only when it happened."""
  parts = []
  if row["nonfinite_worlds"]:
    parts.append(f"non-finite worlds reset: {int(row['nonfinite_worlds'])}")
  if row["overflow_rate"]:
    parts.append(f"overflow {100 * row['overflow_rate']:.2g}%")
  if row["solver_limit_rate"]:
    parts.append(f"solver limit {100 * row['solver_limit_rate']:.2g}%")
  return "".join(f" | {p}" for p in parts)


def _abbrev(name: str) -> str:
  """joint_upper -> ju, torque -> torq: short constraint names for the console line."""
  words = name.split("_")
  return "".join(w[0] for w in words) if len(words) > 1 else name[:4]
