"""The task registry: every task is registered once, here, by its `TaskEntry` (catwarp.env).

A new task is a new module that defines its config, its `Task` class and a `TaskEntry`, plus one
name in the tuple below. `catwarp train NAME` then shows its options, checkpoints record NAME, and
eval, view and resume rebuild it from there.
"""

from __future__ import annotations

from catwarp.env import Task, TaskEntry
from catwarp.tasks import cartpole, g1_box, g1_flat, g1_rough, solo12_flat

TASKS: dict[str, TaskEntry] = {
  e.name: e for e in (g1_flat.G1_FLAT, g1_rough.G1_ROUGH, solo12_flat.SOLO12_FLAT, g1_box.G1_BOX, cartpole.CARTPOLE)
}


def task_entry(name: str) -> TaskEntry:
  try:
    return TASKS[name]
  except KeyError:
    raise ValueError(f"unknown task {name!r}; known tasks: {', '.join(TASKS)}") from None


def make_task(name: str, config=None, **sections) -> Task:
  """The task `name` from its config (None: the defaults), with `sections` (e.g. robot=G1Options(...))
  put in place of the config's own."""
  import dataclasses

  entry = task_entry(name)
  config = dataclasses.replace(config or entry.config(), **sections)
  entry.validate(config)
  return entry.build(config)
