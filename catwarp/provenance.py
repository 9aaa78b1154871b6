"""Where a policy came from: one record per training process of a run (the source tree's commit, the
versions, the device, the command line, the iterations it trained), kept in the checkpoint under
`provenance` and in the run folder's run.json, and copied into the JSON of every evaluation."""

from __future__ import annotations

import importlib.metadata
import os
import pathlib
import re
import socket
import subprocess
import sys
import time

COMMAND: list[str] | None = None
"""The command line `catwarp.cli.main` was given (set there); None: sys.argv (a spawned rank's, say)."""
SOURCE_ROOT = pathlib.Path(__file__).resolve().parents[1]
"""The folder above the catwarp package: a git checkout when catwarp is installed from one (-e)."""


SOURCE_ENV = "CATWARP_SOURCE"
"""For a copy of a checkout without its .git (a GPU machine's, bench/lease_job.sh): the commit it was
copied from, with "+dirty" after it when its tracked files differed (bench/gpu_caches.sh check writes it)."""


def source_tree(root: pathlib.Path = SOURCE_ROOT) -> dict | None:
  """{"commit": 40 hex digits, "dirty": whether tracked files differ from it} of the checkout at
  `root`, else what $CATWARP_SOURCE says of the copy, else None (a wheel, or git cannot tell)."""
  if not (root / ".git").exists():
    given = os.environ.get(SOURCE_ENV, "").strip()
    commit, _, flag = given.partition("+")
    if re.fullmatch(r"[0-9a-f]{40}", commit) and flag in ("", "dirty"):
      return {"commit": commit, "dirty": flag == "dirty"}
    return None

  def git(*args: str) -> str | None:
    try:
      proc = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
      return None
    return proc.stdout if proc.returncode == 0 else None

  commit = git("rev-parse", "HEAD")
  status = git("status", "--porcelain", "--untracked-files=no")
  if commit is None or status is None:
    return None
  return {"commit": commit.strip(), "dirty": bool(status.strip())}


def package_version(package: str) -> str | None:
  """An installed distribution's version (the robot package a model was built from, say), None if absent."""
  try:
    return importlib.metadata.version(package)
  except importlib.metadata.PackageNotFoundError:
    return None


def session(device: str, nworld: int, ranks: int, iteration: int) -> dict:
  """The record of one training process that starts (or resumes) at `iteration`: `device` the torch
  device it trains on ('cpu', 'cuda:0'), `nworld` worlds per rank, `ranks` processes in all."""
  import torch

  import catwarp
  from catwarp.records import environment_facts

  facts = environment_facts()  # source, Python and the simulator and torch versions, as benchmarks record them
  if device.startswith("cuda") and torch.cuda.is_available():
    name = torch.cuda.get_device_name(torch.device(device))
  else:
    name = "cpu"
  return {
    "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    "host": socket.gethostname(),
    "argv": list(sys.argv if COMMAND is None else COMMAND),
    "source": facts["source"],
    "versions": {
      "catwarp": catwarp.__version__,
      "python": facts["python"],
      **facts["versions"],
      "example_robot_data": package_version("example-robot-data"),
    },
    "device": name,
    "nworld": int(nworld),
    "ranks": int(ranks),
    "from_iteration": int(iteration),
    "to_iteration": int(iteration),
  }


def describe(records: list[dict] | None) -> str:
  """One line for a run's records: each process's iterations, device and commit."""
  if not records:
    return "no provenance (a checkpoint from before catwarp kept it)"
  parts = []
  for r in records:
    src = r.get("source")
    commit = "no checkout" if src is None else src["commit"][:10] + (" (modified)" if src["dirty"] else "")
    parts.append(f"it. {r['from_iteration']}-{r['to_iteration']} on {r['device']} x{r['ranks']}, {commit}")
  return "; ".join(parts)
