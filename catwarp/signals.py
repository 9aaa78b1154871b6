"""Stopping a training cleanly: the first SIGINT, SIGTERM or SIGHUP (a closed terminal) finishes the
current iteration and saves; a second one aborts."""

from __future__ import annotations

import pathlib
import signal
import sys
import threading


class Interrupted(Exception):
  """Training stopped by a signal (StopOnSignals) once its current iteration had finished; the checkpoint of
  that iteration is written. `exit_code` is the shell's 128 + signal number."""

  def __init__(self, signum: int, iteration: int, path: pathlib.Path):
    self.exit_code = 128 + signum
    name = signal.Signals(signum).name
    super().__init__(
      f"stopped by {name} after iteration {iteration}; checkpoint written to {path} (resume with --run.resume {path.parent})"
    )


class StopOnSignals:
  """While active (in the main thread), the first SIGINT, SIGTERM or SIGHUP only asks the training
  loop to stop after its current iteration; a second one aborts at once (KeyboardInterrupt)."""

  SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

  def __init__(self, announce: bool):
    self.signum, self.announce, self._old = 0, announce, {}

  def _handle(self, signum, frame):
    if self.signum:
      raise KeyboardInterrupt
    self.signum = signum
    if self.announce:
      print(
        f"catwarp: {signal.Signals(signum).name}: stopping after this iteration (again to abort)",
        file=sys.stderr,
        flush=True,
      )

  def __enter__(self):
    if threading.current_thread() is threading.main_thread():
      self._old = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
      for s in self.SIGNALS:  # restart interrupted system calls: gloo's and NCCL's waits do not expect EINTR
        signal.siginterrupt(s, False)
    return self

  def __exit__(self, *exc):
    for s, h in self._old.items():
      signal.signal(s, h)
