"""Shared helpers of the bench scripts: the JSON records, and spreading a sweep's runs over the
GPUs of one host."""

from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import time
from collections.abc import Callable

from catwarp.records import environment_facts, write_json  # noqa: F401  (re-exported for the scripts)


def gpu_slots(spec: str) -> list[str]:
  """The GPUs a sweep spreads its runs over, one run per GPU at a time: "1" (default) the first
  visible one, "N" the first N, "all" every visible one. Visible: CUDA_VISIBLE_DEVICES's entries
  where it is set, else every CUDA device torch counts. Returns what each run's process gets as
  its CUDA_VISIBLE_DEVICES."""
  env = os.environ.get("CUDA_VISIBLE_DEVICES")
  if env is not None and env.strip():
    visible = [d.strip() for d in env.split(",") if d.strip()]
  else:
    import torch

    visible = [str(i) for i in range(torch.cuda.device_count())]
  if spec == "all":
    want = len(visible)
  elif spec.isdigit() and int(spec) >= 1:
    want = int(spec)
  else:
    raise SystemExit(f"--gpus: expected a count >= 1 or 'all', got {spec!r}")
  if want > max(len(visible), 1):
    raise SystemExit(f"--gpus {spec}: only {len(visible)} GPU(s) visible ({','.join(visible) or 'none'})")
  return visible[:want] if visible else ["0"]


def fan_out(
  jobs: dict[str, list[str]],
  gpus: list[str],
  logs: pathlib.Path,
  on_done: Callable[[str, int], None] | None = None,
  poll_s: float = 0.5,
) -> dict[str, int]:
  """Run every job (name -> argv) as its own process, at most one per GPU of `gpus` at a time, in
  the order given: each sees only its GPU (CUDA_VISIBLE_DEVICES) and writes stdout and stderr to
  logs/NAME.log. on_done(name, returncode) runs in this thread as each job ends (a sweep merges
  its rows there). Returns name -> return code. An exception or a signal here (KeyboardInterrupt)
  terminates the jobs still running, so that none outlives the sweep."""
  logs.mkdir(parents=True, exist_ok=True)
  queue, free = list(jobs.items()), list(gpus)
  running: dict[str, tuple[subprocess.Popen, str, object]] = {}
  codes: dict[str, int] = {}
  try:
    while queue or running:
      while queue and free:
        name, argv = queue.pop(0)
        gpu = free.pop(0)
        log = open(logs / f"{name}.log", "w")  # noqa: SIM115  (closed when the job ends)
        env = {**os.environ, "CUDA_VISIBLE_DEVICES": gpu}
        running[name] = (subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=env), gpu, log)
      time.sleep(poll_s)
      for name, (proc, gpu, log) in list(running.items()):
        if proc.poll() is not None:
          log.close()
          del running[name]
          free.append(gpu)
          codes[name] = proc.returncode
          if on_done is not None:
            on_done(name, proc.returncode)
  finally:
    for proc, _, _log in running.values():
      proc.terminate()
    for proc, _, log in running.values():
      try:
        proc.wait(timeout=30)
      except subprocess.TimeoutExpired:
        proc.kill()
      log.close()
  return codes


def last_line(log: pathlib.Path) -> str:
  """The last non-empty line of a job's log (what a failed run said last), or ''."""
  try:
    lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
  except OSError:
    return ""
  return lines[-1] if lines else ""


def move_runs(part: pathlib.Path, runs: pathlib.Path) -> None:
  """A merged unit's run folders (part/runs/*) into the sweep's runs/, replacing any of one name."""
  for run in sorted((part / "runs").glob("*")):
    shutil.rmtree(runs / run.name, ignore_errors=True)
    runs.mkdir(parents=True, exist_ok=True)
    shutil.move(str(run), str(runs / run.name))


def remove_part(part: pathlib.Path) -> None:
  """A merged unit's folder, and the parts folder once it holds no other."""
  shutil.rmtree(part)
  try:
    part.parent.rmdir()
  except OSError:
    pass
