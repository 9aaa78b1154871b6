"""catwarp/prefetch.py: torch's compiler stack imported on a thread beside the env's construction."""

import os
import subprocess
import sys

from catwarp import prefetch

PROBE = """
import sys, torch
from catwarp import prefetch
assert "torch._dynamo" not in sys.modules, "the probe needs a process that has not imported it yet"
thread = prefetch.start(prefetch.modules_for({compiled}))
if thread is not None:
  assert thread.daemon and thread.name == "catwarp-prefetch"
  thread.join()
print(thread is not None, "torch._dynamo" in sys.modules, "torch._inductor.compile_fx" in sys.modules)
"""


def _probe(compiled: bool, flag: str | None) -> str:
  env = {k: v for k, v in os.environ.items() if k != "CATWARP_PREFETCH_IMPORTS"}
  if flag is not None:
    env["CATWARP_PREFETCH_IMPORTS"] = flag
  proc = subprocess.run(
    [sys.executable, "-c", PROBE.format(compiled=compiled)], capture_output=True, text=True, env=env
  )
  assert proc.returncode == 0, proc.stderr[-2000:]
  return proc.stdout.split()


def test_the_thread_imports_the_compiler_stack_a_run_needs():
  """On by default; an eager run gets dynamo alone (Adam's constructor imports it), a compiled run
  Inductor's compiler as well; CATWARP_PREFETCH_IMPORTS=0 starts nothing."""
  assert _probe(compiled=False, flag=None) == ["True", "True", "False"]
  assert _probe(compiled=True, flag="1") == ["True", "True", "True"]
  assert _probe(compiled=True, flag="0") == ["False", "False", "False"]


def test_a_failing_import_stops_the_thread_quietly_and_is_left_to_the_caller(monkeypatch):
  monkeypatch.delenv("CATWARP_PREFETCH_IMPORTS", raising=False)  # on by default
  sys.modules.pop("catwarp_no_such_module", None)
  thread = prefetch.start(("json", "catwarp_no_such_module", "catwarp_never_reached"))
  thread.join(timeout=30)
  assert not thread.is_alive()
  assert "json" in sys.modules and "catwarp_no_such_module" not in sys.modules
  assert prefetch.start(()) is None


def test_modules_for_adds_inductor_only_when_compiling():
  assert prefetch.modules_for(False) == ("torch._dynamo",)
  assert prefetch.modules_for(True)[0] == "torch._dynamo" and "torch._inductor.compile_fx" in prefetch.modules_for(True)
