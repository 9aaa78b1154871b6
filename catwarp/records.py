"""JSON records of evaluations and benchmarks: written atomically, headed by where they were measured."""

from __future__ import annotations

import json
import pathlib
import time


def _is_array(value) -> bool:
  """A list (of lists) of numbers, strings, booleans or None: one line of the file."""
  if isinstance(value, (list, tuple)):
    return all(_is_array(v) for v in value)
  return not isinstance(value, dict)


def dumps(payload, indent: int = 2, _level: int = 0) -> str:
  """json.dumps with `indent`, but every array (a list of lists of scalars, as paths and curves
  are) on one line: a 0.1 s trace of 8 worlds is 10 kB rather than 100 kB of one number a line."""
  if not isinstance(payload, (dict, list, tuple)) or (not isinstance(payload, dict) and _is_array(payload)):
    return json.dumps(payload, default=float)
  pad, inner = " " * (indent * _level), " " * (indent * (_level + 1))
  if isinstance(payload, dict):
    if not payload:
      return "{}"
    items = [f"{inner}{json.dumps(str(k))}: {dumps(v, indent, _level + 1)}" for k, v in payload.items()]
    return "{\n" + ",\n".join(items) + f"\n{pad}}}"
  return "[\n" + ",\n".join(f"{inner}{dumps(v, indent, _level + 1)}" for v in payload) + f"\n{pad}]"


def write_json(path: str | pathlib.Path, payload: dict) -> pathlib.Path:
  """Every benchmark's JSON, written atomically (a temporary file, then a rename): a reader, or a
  run cut short, never leaves half a file. Arrays take one line each (`dumps`)."""
  path = pathlib.Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  tmp = path.with_name(f".{path.name}.tmp")
  try:
    tmp.write_text(dumps(payload))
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
