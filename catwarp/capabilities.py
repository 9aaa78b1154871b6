"""What a task can do beyond the Task protocol (catwarp/env.py), declared by inheriting these
classes; evaluation, the suite and the viewer ask `isinstance(task, ...)` rather than probing for
attributes.

  Commanded          its policy tracks a command per world that evaluation can fix (velocity tasks)
  FixableCommands    its config can be turned into one that tracks a fixed command (their sections)
  TiledTerrain       its worlds walk on the tiles of a terrain grid (rough terrain)
  Targeted           its policy brings something to a target that evaluation can place and move (the box)
  HasSuite           it brings an evaluation suite: how many worlds it needs and how to run it
  HasSignals         it adds figures of its own to the viewer's panels and the recordings
  Mirrored           its observation and action mirror about the robot's sagittal plane (symmetry loss)
  HasCurriculumState it keeps per-world curriculum state in each checkpoint, for a resume on fresh worlds
"""

from __future__ import annotations

import abc

import numpy as np


class Commanded(abc.ABC):
  """A task whose policy follows a command (commands_size values per world, e.g. v_x, v_y, w_z)."""

  @abc.abstractmethod
  def set_commands(self, io, commands: np.ndarray | None, now: bool = False) -> None:
    """Give world i the fixed command commands[i] (nworld, commands_size) from its next reset on,
    and with `now` from this step on; None goes back to sampling."""

  @abc.abstractmethod
  def commands(self) -> np.ndarray:
    """(nworld, commands_size) the commands tracked now."""

  @abc.abstractmethod
  def command_range(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(lowest, highest) command sampled in training, per component."""


class FixableCommands(abc.ABC):
  """A task config whose policy's command evaluation can fix (the sections of a Commanded task)."""

  @abc.abstractmethod
  def with_fixed_command(self, command: tuple[float, ...] | None, resample_s: float | None):
    """The config for evaluation: track `command` in every world instead of sampling (None keeps the
    training's sampling), resampled every `resample_s` seconds (None: as trained)."""


class TiledTerrain(abc.ABC):
  """A task on a catwarp.terrain.TerrainGrid (`grid`): its worlds can be held on chosen tiles."""

  grid: object  # catwarp.terrain.TerrainGrid

  @abc.abstractmethod
  def set_tiles(self, io, levels: np.ndarray | None, kinds: np.ndarray | None = None) -> None:
    """Hold world i on tile (levels[i], kinds[i]) (nworld,) from its next reset on, the curriculum
    off; None gives the worlds back to the curriculum."""

  @abc.abstractmethod
  def level_counts(self) -> np.ndarray:
    """(nrow,) worlds per terrain level now."""


class Targeted(abc.ABC):
  """A task whose goal is a target place (the box transport's drop-off) evaluation can choose."""

  @abc.abstractmethod
  def set_targets(self, io, polar: np.ndarray | None) -> None:
    """From the next reset on, world i's target at polar[i] = (distance, bearing from the robot's
    heading) (nworld, 2); None goes back to the training's targets."""

  @abc.abstractmethod
  def move_targets(self, io, xy: np.ndarray, worlds: np.ndarray | None = None) -> None:
    """Move the targets of `worlds` (default: all) to the world-frame points xy (k, 2) now."""

  @abc.abstractmethod
  def targets(self, io) -> np.ndarray:
    """(nworld, 3) the targets' world-frame positions now."""


class HasSuite(abc.ABC):
  """A task with an evaluation suite of its own (catwarp/suite.py's for velocity tracking)."""

  @abc.abstractmethod
  def suite_worlds(self, cfg) -> int:
    """Worlds the suite needs under its config `cfg` (one per trial), before the env is built."""

  @abc.abstractmethod
  def run_suite(self, env, policy, cfg) -> dict:
    """Run the suite on `env` (of suite_worlds(cfg) worlds) with `policy`: its cases, tables and
    verdicts as JSON-ready data."""


class HasSignals(abc.ABC):
  """A task with per-step figures of its own for the viewer's panels and the recordings
  (catwarp/readouts.py); they are read on the host, a few worlds at a time, never in training."""

  @abc.abstractmethod
  def viewer_signals(self) -> tuple:
    """Its catwarp.readouts.Signal entries, in column order."""

  @abc.abstractmethod
  def read_signals(self, env) -> np.ndarray:
    """(nworld, len(viewer_signals())) their values after the last step."""


class Mirrored(abc.ABC):
  """A task whose state and action have sagittal mirror images (paper Eq. 5: M_s, M_a), for the
  symmetry loss (catwarp/symmetry.py, --ppo.symmetry-coef)."""

  @abc.abstractmethod
  def mirror(self, mjm):
    """The task's catwarp.symmetry.Mirror for its compiled model `mjm` (ValueError when this
    task's robot declares no mirror)."""


class HasCurriculumState(abc.ABC):
  """A task whose worlds earn curriculum state during training (the terrain levels) that a resume
  should not lose when it starts from fresh worlds: no state.pt beside the checkpoint (a lease that
  brought back only model.pt), several ranks, another world count. The runner writes
  curriculum_state() into every checkpoint and hands it back to restore_curriculum_state()."""

  @abc.abstractmethod
  def curriculum_state(self, io) -> dict[str, np.ndarray]:
    """Small per-world arrays (a few bytes a world), host copies."""

  @abc.abstractmethod
  def restore_curriculum_state(self, io, state: dict[str, np.ndarray]) -> str:
    """Take `state` (curriculum_state() of another run of this task, of any world count) into these
    fresh worlds before their first reset; returns what was restored, in a few words."""
