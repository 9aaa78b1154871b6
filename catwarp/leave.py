"""Ending a catwarp process without the interpreter's finalisation.

Tearing down torch's, Warp's and MuJoCo's modules and C++ statics after everything is written costs
seconds (2.5 s after a 3-iteration g1-flat run on a 2-core CPU) and, in a rank of `train --gpus N`
whose gloo or NCCL threads have just stopped, aborted the process now and then ("terminate called
without an active exception", exit -6), on a clean finish as after a signal. `leave` does first what
an exit must do: non-daemon threads are joined, atexit handlers run (logging's flush and
multiprocessing's clean-up among them) and the standard streams are flushed; catwarp's own files are
closed when written. Then the process ends with `code`."""

from __future__ import annotations

import atexit
import os
import sys
import threading
from typing import NoReturn


def leave(code: int) -> NoReturn:
  for thread in threading.enumerate():
    if thread is not threading.main_thread() and not thread.daemon:
      thread.join()
  atexit._run_exitfuncs()
  for stream in (sys.stdout, sys.stderr):
    try:
      stream.flush()
    except (OSError, ValueError):  # a closed pipe or stream: nothing left to lose
      pass
  os._exit(code)
