"""`catwarp prebuild`: compile a task's CUDA kernels on a machine without a GPU.

A first `catwarp train` on a fresh GPU machine spends minutes compiling Warp modules (MuJoCo-Warp's
and ours) before its first step. Warp compiles CUDA code with NVRTC, which its wheel carries, so
the binaries need no GPU to build, only the modules as the task defines them. `prebuild`

  1. builds the task's env exactly as `catwarp train TASK [OPTIONS]` would, on Warp's CPU device with
     a few worlds, and runs what a training run launches: construction, the curricula at the start
     and the end of training, the step (captured), resets and the statistics;
  2. records every kernel module that was launched and the CUDA block size each launch asks for;
  3. compiles each (module, block size) for every `--arch` into Warp's kernel cache (or `--out DIR`:
     the cache of a GPU run with `WARP_CACHE_PATH=DIR`), under the name a GPU run looks for.

A GPU of that architecture sharing the cache (a shared file system, or the folder copied over)
then loads those modules instead of compiling them. Not covered: the kernels and block sizes
MuJoCo-Warp picks only on a GPU (a few of its code paths branch on the device); they compile at the
GPU's first step as before. It builds CUBINs, what Warp loads when the driver
is older than Warp's CUDA toolkit; with a driver at least that new Warp loads PTX of the card's
arch instead, which `--ptx` builds as well. `prebuild.json` in the cache lists, per task, what was
built. `--check` compiles nothing: it runs steps 1-2 and lists the modules whose files of step 3
the cache lacks (a cache built before a kernel changed lacks that kernel's module).

Shapes: none cross this boundary; it writes files only.
"""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import dataclasses
import json
import os
import pathlib
import time

import warp as wp

DEFAULT_ARCH = (90,)
"""sm_90: the H100 and H200."""
CUDA_DEFAULT_BLOCK_DIM = 256
"""What wp.launch uses on a GPU when a launch names no block size."""
NWORLD = 4
"""Worlds of the CPU env: the kernels do not depend on the count, only the time to step does."""


@dataclasses.dataclass(frozen=True)
class Built:
  modules: int
  """(module, block size) variants recorded."""
  compiled: int
  """Of those x archs x formats, the files compiled now (the rest were in the cache already)."""
  cache_dir: str
  seconds: float


@contextlib.contextmanager
def record_launches():
  """Within the block, every wp.launch / wp.launch_tiled adds its kernel's module and the block size
  a CUDA launch of it would use to the yielded {Module: set[int]}; so does every
  wp.get_suggested_block_size, with the module's own default block size: on a GPU that occupancy
  query loads the module in that variant, whatever block size the launch after it names
  (MuJoCo-Warp's nxn broadphase asks it before launching at 128, so a GPU run compiled its
  256-thread variant itself)."""
  launched: dict = collections.defaultdict(set)
  launch, launch_tiled, suggest = wp.launch, wp.launch_tiled, wp.get_suggested_block_size

  def cuda_block_dim(block_dim) -> int:
    return CUDA_DEFAULT_BLOCK_DIM if block_dim is None or block_dim <= 0 else int(block_dim)

  def recorded(original):
    def call(kernel, *args, **kwargs):
      launched[kernel.module].add(cuda_block_dim(kwargs.get("block_dim")))
      return original(kernel, *args, **kwargs)

    return call

  def suggested(kernel, *args, **kwargs):
    launched[kernel.module].add(cuda_block_dim(kernel.module.options.get("block_dim")))
    return suggest(kernel, *args, **kwargs)

  wp.launch, wp.launch_tiled, wp.get_suggested_block_size = recorded(launch), recorded(launch_tiled), suggested
  try:
    yield launched
  finally:
    wp.launch, wp.launch_tiled, wp.get_suggested_block_size = launch, launch_tiled, suggest


def exercise(env) -> None:
  """What a training run launches on its env, outside the PPO update (which is torch)."""
  for progress in (0.0, 1.0):  # the curricula's two ends (terrain levels, push strengths, ramps)
    env.set_progress(progress)
    for _ in range(3):
      env.step()
    env.pop_stats()
  env.reset()
  wp.synchronize()


def compile_for(
  module, block_dims: set[int], archs: tuple[int, ...], cache_dir: pathlib.Path, ptx: bool = False
) -> int:
  """module's CUBINs (and with `ptx` its PTX) for every block size and arch into
  cache_dir/<its identifier>/, the folder a GPU run whose Warp kernel cache is cache_dir looks in;
  returns how many files were compiled (Warp skips those already there)."""
  compiled, default = 0, module.options["block_dim"]
  try:
    for block_dim in sorted(block_dims):
      module.options["block_dim"] = block_dim  # the variant a launch with this block size loads
      folder = cache_dir / module.get_module_identifier(block_dim)
      for arch in archs:
        for use_ptx in (False, True) if ptx else (False,):
          before = _binaries(folder)
          wp.compile_aot_module(module, arch=arch, module_dir=folder, use_ptx=use_ptx)
          compiled += len(_binaries(folder) - before)
  finally:
    module.options["block_dim"] = default
  return compiled


def _binaries(folder: pathlib.Path) -> set[pathlib.Path]:
  return set(folder.glob("*.cubin")) | set(folder.glob("*.ptx"))


def cache_files(module, block_dims: set[int], archs: tuple[int, ...], cache_dir: pathlib.Path, ptx: bool = False):
  """What compile_for writes for module and a GPU run needs to skip compiling it, as (module name,
  path): per block size its metadata and, per arch and format, its binary (Warp's names:
  <identifier>.meta, <identifier>.sm<arch>.cubin / .ptx)."""
  out = []
  for block_dim in sorted(block_dims):
    ident = module.get_module_identifier(block_dim)
    out.append((module.name, cache_dir / ident / f"{ident}.meta"))
    for arch in archs:
      for ext in ("cubin", "ptx") if ptx else ("cubin",):
        out.append((module.name, cache_dir / ident / f"{ident}.sm{arch}.{ext}"))
  return out


def launched_modules(train_args) -> dict:
  """{Module: CUDA block sizes} that `exercise` launches on the CPU env of `train_args` (a cli.Train)."""
  from catwarp.env import Env

  task = train_args.entry.build(train_args.task)
  env_cfg = dataclasses.replace(train_args.env, device="cpu", nworld=NWORLD)
  with record_launches() as launched:
    exercise(Env(task, env_cfg, train_args.cat))
  return dict(launched)


def build(
  launched: dict, archs: tuple[int, ...], cache_dir: pathlib.Path, ptx: bool = False, workers: int | None = None
) -> int:
  """compile_for every module of `launched` on `workers` threads (NVRTC releases the GIL)."""
  with concurrent.futures.ThreadPoolExecutor(max_workers=workers or os.cpu_count()) as pool:
    return sum(pool.map(lambda item: compile_for(item[0], item[1], archs, cache_dir, ptx), launched.items()))


def cache_dir_for(out: str | None) -> pathlib.Path:
  """Where a GPU run finds the binaries: Warp's own kernel cache, or for `out` the folder that Warp
  uses when WARP_CACHE_PATH=out (a subfolder per Warp version)."""
  if out is None:
    return pathlib.Path(wp.config.kernel_cache_dir)
  return pathlib.Path(out).resolve() / wp.config.version


def _require_archs(archs: tuple[int, ...]) -> None:
  if not archs or any(a < 50 for a in archs):
    raise ValueError(f"--arch takes CUDA compute capabilities such as 90 (H100, H200), got {list(archs)}")


@dataclasses.dataclass(frozen=True)
class Checked:
  files: int
  """Files (binaries and metadata) a prebuild of these archs and formats writes."""
  missing: tuple[str, ...]
  """Names of the modules with one of them absent from the cache, sorted."""
  cache_dir: str


def check(train_args, archs: tuple[int, ...] = DEFAULT_ARCH, out: str | None = None, ptx: bool = False) -> Checked:
  """What prebuild(train_args, archs, out, ptx) would compile, without compiling it: the modules of
  the task whose files cache_dir_for(out) lacks."""
  _require_archs(archs)
  wp.init()
  cache = cache_dir_for(out)
  paths = [mp for m, dims in launched_modules(train_args).items() for mp in cache_files(m, dims, archs, cache, ptx)]
  missing = sorted({name for name, path in paths if not path.is_file()})
  return Checked(len(paths), tuple(missing), str(cache))


def prebuild(
  train_args,
  archs: tuple[int, ...] = DEFAULT_ARCH,
  out: str | None = None,
  ptx: bool = False,
  workers: int | None = None,
) -> Built:
  """The CUDA binaries of `train_args`' task (a cli.Train) for `archs`, as described above, into
  cache_dir_for(out). The CPU env itself uses Warp's own cache as always."""
  _require_archs(archs)
  t0 = time.perf_counter()
  wp.init()
  cache = cache_dir_for(out)
  cache.mkdir(parents=True, exist_ok=True)
  launched = launched_modules(train_args)
  compiled = build(launched, archs, cache, ptx, workers)
  identifiers = sorted(m.get_module_identifier(bd) for m, dims in launched.items() for bd in dims)
  path = cache / "prebuild.json"  # one entry per task built into this cache, the latest build of each
  manifest = json.loads(path.read_text()) if path.is_file() else {}
  manifest[train_args.task_name] = {
    "archs": list(archs), "formats": ["cubin", "ptx"] if ptx else ["cubin"], "warp": wp.__version__,
    "modules": identifiers,
  }  # fmt: skip
  tmp = path.with_suffix(".tmp")
  tmp.write_text(json.dumps(manifest, indent=1))
  tmp.replace(path)
  return Built(len(identifiers), compiled, str(cache), time.perf_counter() - t0)
