"""JSON records of evaluations and benchmarks: written atomically, headed by where they were measured."""

from __future__ import annotations

import json
import pathlib
import time


def write_json(path: str | pathlib.Path, payload: dict) -> pathlib.Path:
  """Every benchmark's JSON, written atomically (a temporary file, then a rename): a reader, or a
  run cut short, never leaves half a file."""
  path = pathlib.Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  tmp = path.with_name(f".{path.name}.tmp")
  try:
    tmp.write_text(json.dumps(payload, indent=2, default=float))
    tmp.replace(path)
  except BaseException:  # a full disk: no partial temporary file is left behind
    tmp.unlink(missing_ok=True)
    raise
  return path


def environment_facts() -> dict:
  """Device name, date, source commit and versions: the header of every JSON a benchmark writes."""
  import platform

  import mujoco
  import mujoco_warp as mjw
  import torch
  import warp as wp

  from catwarp.provenance import source_tree

  dev = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "cpu"
  return {
    "device": dev,
    "date": time.strftime("%Y-%m-%dT%H:%M:%S"),
    "source": source_tree(),  # the commit measured (catwarp/provenance.py), None off a checkout
    "python": platform.python_version(),
    "versions": {
      "warp": wp.__version__,
      "mujoco": mujoco.__version__,
      "mujoco_warp": mjw.__version__,
      "torch": torch.__version__,
    },
  }
