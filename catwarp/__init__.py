"""catwarp: Constraints-as-Terminations PPO for humanoids, native on MuJoCo-Warp."""

import os
import time

# The first catwarp code a process runs: start-up figures count the imports from here.
STARTED = time.perf_counter()

import warp as wp  # noqa: E402

# Warp prints a line per module load; keep the console for the training progress line.
if os.environ.get("CATWARP_VERBOSE", "0") == "0":
  wp.config.quiet = True
  wp.config.log_level = wp.LOG_WARNING

__version__ = "0.1.0"

# The main names, imported on first use (PEP 562) so that `import catwarp` stays light.
_EXPORTS = {
  "Env": "catwarp.env", "TaskBuffers": "catwarp.env", "TaskEntry": "catwarp.env", "Metric": "catwarp.env",
  "EnvConfig": "catwarp.config", "CaTConfig": "catwarp.config", "PPOConfig": "catwarp.config", "RunConfig": "catwarp.config",
  "Runner": "catwarp.runner", "load_checkpoint": "catwarp.runner",
  "TASKS": "catwarp.tasks", "make_task": "catwarp.tasks", "task_entry": "catwarp.tasks",
  "RobotDescription": "catwarp.robots.description",
  "evaluate_checkpoint": "catwarp.evaluate", "env_and_policy_from_checkpoint": "catwarp.evaluate",
  "evaluate_suite": "catwarp.suite",
}  # fmt: skip
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
  if name in _EXPORTS:
    import importlib

    return getattr(importlib.import_module(_EXPORTS[name]), name)
  raise AttributeError(f"module 'catwarp' has no attribute {name!r}")
