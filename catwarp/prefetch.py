"""Imports a training process needs later, started on a thread beside the env's construction.

Adam's constructor imports torch's compiler front end (torch._dynamo: 1.4-2.2 s on a 2-core CPU
machine, 3.3 s of a fresh H200 machine's start-up), and a compiled run's first torch.compile imports
Inductor as well. Much of the env's construction runs in C with the GIL released (Warp's module
loads and launches go through ctypes), so importing these meanwhile takes them off the start-up's
critical path. Python's per-module import locks make the main thread wait for a
module the thread is still importing, never import it twice; an import that fails here is left for
the main thread to raise where it needs the module.

CATWARP_PREFETCH_IMPORTS=0 turns it off (bench/cold_start.py compares both).
"""

from __future__ import annotations

import importlib
import os
import threading

# what every training process imports later (torch.optim.Adam's constructor imports the first)
ALWAYS = ("torch._dynamo",)
# what a run that torch.compiles imports at its first compile (the wrappers and the first call)
COMPILED = ("torch._inductor.config", "torch._inductor.compile_fx")


def modules_for(compiled: bool) -> tuple[str, ...]:
  """The modules to prefetch for a run that does (or does not) use torch.compile."""
  return ALWAYS + (COMPILED if compiled else ())


def enabled() -> bool:
  """Whether prefetching is on (CATWARP_PREFETCH_IMPORTS, default 1)."""
  return os.environ.get("CATWARP_PREFETCH_IMPORTS", "1") != "0"


def start(modules: tuple[str, ...]) -> threading.Thread | None:
  """Import `modules` in order on a daemon thread; None when prefetching is off. Join it (a few
  seconds at most) before the process exits early, so that no import is cut off mid-way."""
  if not enabled() or not modules:
    return None
  thread = threading.Thread(target=_import_all, args=(modules,), name="catwarp-prefetch", daemon=True)
  thread.start()
  return thread


def _import_all(modules: tuple[str, ...]) -> None:
  for name in modules:
    try:
      importlib.import_module(name)
    except Exception:  # the main thread's own import raises it where the module is needed
      return
