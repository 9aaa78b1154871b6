"""What one iteration's env counters (Env.pop_stats) say: the figures of its history row, and the
stops for too many non-finite or overflowed world-steps."""

from __future__ import annotations

import pathlib

import numpy as np

from catwarp.checkpoints import kept_in
from catwarp.config import RunConfig
from catwarp.kernels.mdp import Stat


def stop_on_faults(stats: np.ndarray, run_cfg: RunConfig, iteration: int, folder: pathlib.Path) -> None:
  """Raise (one line) when more than --run.max-nan-fraction of the world-steps were non-finite, or
  more than --run.max-overflow-fraction overflowed their contact/constraint buffers."""
  steps = max(stats[Stat.STEPS], 1.0)
  if stats[Stat.NAN_WORLDS] / steps > run_cfg.max_nan_fraction:
    raise FloatingPointError(
      f"{int(stats[Stat.NAN_WORLDS])} of {int(steps)} world-steps had a non-finite state in iteration "
      f"{iteration}; stopping ({kept_in(folder)})"
    )
  if stats[Stat.OVERFLOW_WORLDS] / steps > run_cfg.max_overflow_fraction:
    raise OverflowError(
      f"contact/constraint buffers overflowed in {int(stats[Stat.OVERFLOW_WORLDS])} of {int(steps)} world-steps in "
      f"iteration {iteration}; raise --env.nconmax / --env.njmax ({kept_in(folder)})"
    )


def iteration_figures(stats: np.ndarray, violated: np.ndarray, task, policy_dt: float) -> dict[str, float]:
  """Per world-step means of the counters (reward, the task's metrics, delta, falls, faults), per
  episode ones (return, length in s; NaN before any episode ended) and, per constraint term of
  task.layout, its violated elements per world-step (`violation/<term>`)."""
  steps = max(stats[Stat.STEPS], 1.0)
  episodes = stats[Stat.EPISODES]
  row = {
    "reward": stats[Stat.REWARD_SUM] / steps,
    **{m.name: stats[Stat.SIZE + j] / steps for j, m in enumerate(task.metrics)},
    "delta": stats[Stat.DELTA_SUM] / steps,
    "episode_return": stats[Stat.RETURN_SUM] / episodes if episodes else float("nan"),
    "episode_length_s": stats[Stat.LENGTH_SUM] / episodes * policy_dt if episodes else float("nan"),
    "fall_rate": stats[Stat.FALLS] / steps,
    "overflow_rate": stats[Stat.OVERFLOW_WORLDS] / steps,
    "solver_limit_rate": stats[Stat.SOLVER_LIMIT] / steps,
    "nonfinite_worlds": stats[Stat.NAN_WORLDS],
  }
  for term, sl in task.layout.slices().items():
    row[f"violation/{term}"] = float(violated[sl].sum() / steps)
  return row
