"""Shared helpers of the benchmarks: device and version facts for every JSON they write."""

from __future__ import annotations

import json
import pathlib
import platform
import time


def environment_facts() -> dict:
  import mujoco
  import mujoco_warp
  import torch
  import warp as wp

  dev = "cpu"
  if torch.cuda.is_available():
    dev = torch.cuda.get_device_name(0)
  return {
    "device": dev,
    "date": time.strftime("%Y-%m-%dT%H:%M:%S"),
    "python": platform.python_version(),
    "versions": {
      "warp": wp.__version__,
      "mujoco": mujoco.__version__,
      "mujoco_warp": mujoco_warp.__version__,
      "torch": torch.__version__,
    },
  }


def write_json(path: str | pathlib.Path, payload: dict) -> pathlib.Path:
  path = pathlib.Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  path.write_text(json.dumps(payload, indent=2, default=float))
  return path
