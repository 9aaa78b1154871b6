"""Task registry: a task is a typed config plus a choice of kernels (see catwarp.env.Task)."""

from __future__ import annotations

TASKS = ("g1-flat", "cartpole")


def make_task(name: str, velocity=None, cartpole=None, robot=None):
  """Task object by name; `velocity`/`cartpole` are the task configs, `robot` the G1Options (None: defaults)."""
  if name == "g1-flat":
    from catwarp.tasks.velocity import VelocityTask

    return VelocityTask(velocity, robot=robot, name=name)
  if name == "cartpole":
    from catwarp.tasks.cartpole import CartPoleTask

    return CartPoleTask(cartpole)
  raise ValueError(f"unknown task {name!r}; known tasks: {', '.join(TASKS)}")
