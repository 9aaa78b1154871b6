"""Cold start-up: what a first `catwarp train` on a fresh machine waits, with and without the
parallel compilation of the task's Warp modules (--env.compile-workers).

  python bench/cold_start.py --workers 0 8 --out bench/results/cold_start

Each variant is a fresh process with empty Warp kernel and torch Inductor caches (temporary
folders through WARP_CACHE_PATH and TORCHINDUCTOR_CACHE_DIR) training --iterations iterations;
then the same variant once more on the caches it filled (the warm start a second run sees).
--prebuilt adds a third state per variant: empty caches but for the Warp binaries that `catwarp
prebuild` compiled (on the CPU, no GPU used; its time is `prebuild_s`), what a fresh machine sees
when the binaries were built elsewhere. --caches DIR replaces all of these by one process per variant on
a copy of the caches in DIR (its `warp` and `inductor` folders, as `bench/gpu_caches.sh` lays them
under /tmp/kcache): a GPU lease's start-up on the binaries prebuilt on another machine, with DIR left
as it was. OUT/cold_start.json: per variant and cache state, the
process wall time, the start-up stages the checkpoint records (imports, env construction with its
Warp compilation, runner), the warm-up iterations (torch.compile and graph capture) and the Warp
modules the process compiled itself (`modules_compiled`, from Warp's load lines). Options this
script does not know go to `catwarp train`. --prefetch 1 0 runs each variant with and without the
import of torch's compiler stack beside the env's construction (catwarp/prefetch.py).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from common import environment_facts, write_json  # noqa: E402


def parse(argv: list[str] | None):
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--task", default="g1-flat")
  p.add_argument("--nworld", type=int, default=4096)
  p.add_argument("--workers", type=int, nargs="+", default=[0, 8], help="--env.compile-workers values")
  p.add_argument("--iterations", type=int, default=3, help="training iterations per process (2 are warm-up)")
  p.add_argument("--prefetch", type=int, nargs="+", default=[1], choices=[0, 1],
                 help="CATWARP_PREFETCH_IMPORTS values, each a process of its own per variant (catwarp/prefetch.py)")  # fmt: skip
  p.add_argument("--device", default=None)
  p.add_argument("--prebuilt", action="store_true", help="also a fresh process on `catwarp prebuild`'s binaries")
  p.add_argument("--caches", type=pathlib.Path, default=None,
                 help="only a process per variant on a copy of the caches in this folder (warp/, inductor/)")  # fmt: skip
  p.add_argument("--out", default="runs/bench/cold_start")
  args, train_args = p.parse_known_args(argv)
  if min(args.workers) < 0 or args.iterations < 1 or args.nworld < 1:
    p.error("--workers must be >= 0, --iterations and --nworld >= 1")
  if args.caches is not None and not (args.caches / "warp").is_dir():
    p.error(f"--caches {args.caches} has no warp/ folder (bench/gpu_caches.sh unpack lays one down)")
  if args.caches is not None and args.prebuilt:
    p.error("--caches and --prebuilt are two ways to seed the caches: give one")
  return args, train_args


def copy_caches(src: pathlib.Path, dst: pathlib.Path) -> int:
  """The warp/ and inductor/ folders of src (inductor's may be absent) copied under dst; returns
  the number of Warp CUDA binaries (CUBIN or PTX) that came."""
  for name in ("warp", "inductor"):
    if (src / name).is_dir():
      shutil.copytree(src / name, dst / name)
  return sum(1 for f in (dst / "warp").rglob("*") if f.suffix in (".cubin", ".ptx"))


def one_run(
  args, train_args: list[str], workers: int, caches: pathlib.Path, run: pathlib.Path, prefetch: int = 1
) -> dict:
  import torch

  cmd = [
    sys.executable, "-m", "catwarp.cli", "train", args.task, "--env.nworld", str(args.nworld),
    "--env.compile-workers", str(workers), "--run.max-iterations", str(args.iterations), "--run.log-dir",
    str(run.parent), "--run.run-name", run.name, "--run.overwrite", "--run.no-console",
  ] + (["--env.device", args.device] if args.device else []) + train_args  # fmt: skip
  env = {
    **os.environ,
    "WARP_CACHE_PATH": str(caches / "warp"),
    "TORCHINDUCTOR_CACHE_DIR": str(caches / "inductor"),
    "CATWARP_VERBOSE": "1",
    "CATWARP_PREFETCH_IMPORTS": str(prefetch),
  }  # fmt: skip  (Warp's module-load lines, counted below)
  t0 = time.perf_counter()
  proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
  wall = time.perf_counter() - t0
  if proc.returncode != 0:
    raise SystemExit(f"cold_start: training failed ({proc.returncode}): {proc.stderr.strip().splitlines()[-1:]}")
  payload = torch.load(run / "model.pt", map_location="cpu", weights_only=False)
  return {"process_wall_s": wall, "startup_stages_s": payload.get("startup", {}),
          "runner_stages_s": payload.get("runner_stages", {}), "ppo_stages_s": payload.get("ppo_stages", {}),
          "warmup_s": payload["warmup_s"],
          "training_s": payload["elapsed_s"], "bookkeeping_s": payload.get("bookkeeping_s", 0.0),
          "iterations": payload["iteration"],
          "modules_compiled": modules_compiled(proc.stdout + proc.stderr)}  # fmt: skip


def modules_compiled(log: str) -> int:
  """Warp modules a process compiled, from Warp's load lines ("Module NAME HASH load on device
  'cuda:0' took 812.34 ms  (compiled)"); those found in the cache say "(cached)"."""
  return sum(1 for ln in log.splitlines() if ln.startswith("Module ") and ln.rstrip().endswith("(compiled)"))


def prebuild_into(args, train_args: list[str], caches: pathlib.Path) -> float:
  """`catwarp prebuild` of the task for this machine's GPU (sm_90 without one) into the Warp cache
  at caches/warp; returns its wall time."""
  import torch

  arch = "".join(map(str, torch.cuda.get_device_capability())) if torch.cuda.is_available() else "90"
  cmd = [sys.executable, "-m", "catwarp.cli", "prebuild", "--arch", arch, "--out", str(caches / "warp"), args.task,
         "--env.nworld", str(args.nworld)] + train_args  # fmt: skip
  t0 = time.perf_counter()
  proc = subprocess.run(cmd, capture_output=True, text=True)
  if proc.returncode != 0:
    raise SystemExit(f"cold_start: prebuild failed ({proc.returncode}): {proc.stderr.strip().splitlines()[-1:]}")
  return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
  args, train_args = parse(argv)
  out = pathlib.Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  rows = []

  def measured(row: dict) -> None:
    rows.append(row)
    s = row["startup_stages_s"]
    print(f"workers {row['compile_workers']}, prefetch {row['prefetch_imports']}, {row['caches']} caches: process {row['process_wall_s']:.1f} s, "
          f"env {s.get('env_s', 0):.1f} s, warm-up {row['warmup_s']:.1f} s, {row['modules_compiled']} Warp modules "
          "compiled", flush=True)  # fmt: skip
    write_json(out / "cold_start.json", {**environment_facts(), "task": args.task, "nworld": args.nworld,
                                         "train_args": train_args, "rows": rows})  # fmt: skip

  for workers, prefetch in [(w, p) for w in args.workers for p in args.prefetch]:
    variant = {"compile_workers": workers, "prefetch_imports": prefetch}
    if args.caches is not None:
      with tempfile.TemporaryDirectory(prefix="catwarp-caches-") as tmp:
        given = {"given": str(args.caches), "cuda_binaries_given": copy_caches(args.caches, pathlib.Path(tmp))}
        measured({**variant, "caches": "given", **given,
                  **one_run(args, train_args, workers, pathlib.Path(tmp), out / "run", prefetch)})  # fmt: skip
      continue
    with tempfile.TemporaryDirectory(prefix="catwarp-caches-") as tmp:
      for cache in ("cold", "warm"):  # the second process finds the caches the first one filled
        measured({**variant, "caches": cache,
                  **one_run(args, train_args, workers, pathlib.Path(tmp), out / "run", prefetch)})  # fmt: skip
    if args.prebuilt:
      with tempfile.TemporaryDirectory(prefix="catwarp-caches-") as tmp:
        took = prebuild_into(args, train_args, pathlib.Path(tmp))
        measured({**variant, "caches": "prebuilt", "prebuild_s": took,
                  **one_run(args, train_args, workers, pathlib.Path(tmp), out / "run", prefetch)})  # fmt: skip
  return 0


if __name__ == "__main__":
  sys.exit(main())
