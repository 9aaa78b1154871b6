"""Shared helpers of the bench scripts."""

from __future__ import annotations

import json
import pathlib

from catwarp.benchmark import environment_facts  # noqa: F401  (re-exported for the scripts)


def write_json(path: str | pathlib.Path, payload: dict) -> pathlib.Path:
  path = pathlib.Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  path.write_text(json.dumps(payload, indent=2, default=float))
  return path
