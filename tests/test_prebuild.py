"""`catwarp prebuild`: the launches it records on the CPU, the CUDA binaries it writes without a
GPU (Warp's NVRTC), and where a GPU run finds them."""

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import warp as wp

from catwarp import prebuild
from catwarp.cli import main, parse_prebuild


@wp.kernel
def _double(a: wp.array(dtype=float)):
  i = wp.tid()
  a[i] = 2.0 * a[i]


@wp.kernel
def _add_row(a: wp.array(dtype=float)):
  i, _lane = wp.tid()
  a[i] = a[i] + 1.0


def test_recorded_launches_carry_the_block_size_of_a_cuda_launch():
  a = wp.array(np.ones(4, np.float32), device="cpu")
  with prebuild.record_launches() as launched:
    wp.launch(_double, dim=4, inputs=[a], device="cpu")  # no block size: 256 on a GPU
    wp.launch(_double, dim=4, inputs=[a], device="cpu", block_dim=64)
    wp.launch_tiled(_add_row, dim=[4], inputs=[a], device="cpu", block_dim=32)
  np.testing.assert_array_equal(a.numpy(), np.full(4, 5.0, np.float32))  # the launches ran: 1 x 2 x 2 + 1
  assert launched == {_double.module: {256, 64, 32}}  # both kernels live in this file's module
  wp.launch(_double, dim=4, inputs=[a], device="cpu", block_dim=16)  # the originals are back
  assert launched == {_double.module: {256, 64, 32}}
  # the occupancy query loads the module's default variant on a GPU, whatever the launch names
  default, original = _double.module.options["block_dim"], wp.get_suggested_block_size
  try:
    _double.module.options["block_dim"] = 512
    with prebuild.record_launches() as launched:
      assert wp.get_suggested_block_size(_double, "cpu") == (1, 1)  # the original answers
      wp.launch(_double, dim=4, inputs=[a], device="cpu", block_dim=128)
  finally:
    _double.module.options["block_dim"] = default
  assert launched == {_double.module: {512, 128}}
  assert wp.get_suggested_block_size is original  # put back


def test_compile_for_writes_each_variant_where_a_gpu_run_looks(tmp_path):
  module = _double.module
  default = module.options["block_dim"]
  assert prebuild.compile_for(module, {256, 64}, (90,), tmp_path) == 2
  assert module.options["block_dim"] == default  # restored
  names = {bd: module.get_module_identifier(bd) for bd in (256, 64)}
  assert names[256] != names[64]  # one binary per block size, as Warp loads them
  for name in names.values():
    assert (tmp_path / name / f"{name}.sm90.cubin").stat().st_size > 0
    assert (tmp_path / name / f"{name}.meta").is_file()
  assert prebuild.compile_for(module, {256, 64}, (90,), tmp_path) == 0  # already there: skipped
  assert prebuild.compile_for(module, {256}, (90,), tmp_path, ptx=True) == 1  # the PTX a newer driver loads
  assert (tmp_path / names[256] / f"{names[256]}.sm90.ptx").read_text().lstrip().startswith("//")
  written = {p for p in tmp_path.rglob("*") if p.suffix in (".cubin", ".ptx", ".meta")}
  listed = prebuild.cache_files(module, {256, 64}, (90,), tmp_path) + prebuild.cache_files(
    module, {256}, (90,), tmp_path, ptx=True
  )
  assert {path for _, path in listed} == written and {name for name, _ in listed} == {module.name}


def test_out_is_the_cache_of_a_run_with_that_warp_cache_path(tmp_path):
  code = "import warp; warp.config.quiet = True; warp.init(); print(warp.config.kernel_cache_dir)"
  env = {**os.environ, "WARP_CACHE_PATH": str(tmp_path / "kc")}
  proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
  assert pathlib.Path(proc.stdout.strip().splitlines()[-1]) == prebuild.cache_dir_for(str(tmp_path / "kc"))
  assert prebuild.cache_dir_for(None) == pathlib.Path(wp.config.kernel_cache_dir)


def test_the_cartpole_env_launches_ours_and_mujoco_warps_modules():
  launched = prebuild.launched_modules(parse_prebuild(["cartpole"]).train)
  names = {m.name for m in launched}
  assert "catwarp.kernels.cartpole" in names and "catwarp.kernels.cat" in names
  assert any("mujoco_warp" in n or "kernel" in n for n in names - {"catwarp.kernels.cartpole"})
  assert all(dims and all(bd >= 1 for bd in dims) for dims in launched.values())


def test_prebuild_writes_its_manifest(tmp_path, monkeypatch):
  calls = []
  monkeypatch.setattr(prebuild, "build", lambda launched, archs, cache, ptx, workers=None: calls.append(cache) or 7)
  built = prebuild.prebuild(parse_prebuild(["cartpole"]).train, (90,), out=str(tmp_path))
  assert calls == [tmp_path / wp.config.version] and built.compiled == 7 and built.modules >= 10
  manifest = json.loads((tmp_path / wp.config.version / "prebuild.json").read_text())
  assert manifest["cartpole"]["archs"] == [90] and len(manifest["cartpole"]["modules"]) == built.modules
  prebuild.prebuild(parse_prebuild(["cartpole"]).train, (80,), out=str(tmp_path))  # a second build: kept apart
  manifest = json.loads((tmp_path / wp.config.version / "prebuild.json").read_text())
  assert list(manifest) == ["cartpole"] and manifest["cartpole"]["archs"] == [80]


def test_check_lists_the_modules_whose_files_the_cache_lacks(tmp_path, capsys):
  """--check compiles nothing: on an empty cache every module is missing, exit 1; with every file
  compile_for would write but one module's, that module alone; with all of them, exit 0; without a
  module's metadata (which Warp needs to load its binary), that module."""
  train = parse_prebuild(["cartpole"]).train
  cache = prebuild.cache_dir_for(str(tmp_path))
  paths = [
    mp for m, dims in prebuild.launched_modules(train).items() for mp in prebuild.cache_files(m, dims, (90,), cache)
  ]
  modules = sorted({name for name, _ in paths})
  assert len(modules) >= 10 and {path.suffix for _, path in paths} == {".cubin", ".meta"}
  assert all(path.name.endswith(".sm90.cubin") for _, path in paths if path.suffix == ".cubin")
  empty = prebuild.check(train, (90,), out=str(tmp_path))
  assert empty.files == len(paths) and list(empty.missing) == modules and empty.cache_dir == str(cache)
  assert not any(tmp_path.rglob("*.cubin"))  # nothing compiled
  assert main(["prebuild", "--check", "--out", str(tmp_path), "cartpole"]) == 1
  line = capsys.readouterr().out.strip().splitlines()[-1]
  assert line.startswith(
    f"prebuild --check: {len(modules)} kernel modules of cartpole lack files for sm_90 in {cache}: "
  )
  stale = "catwarp.kernels.cartpole"  # as after an edit of that kernel: its files are under another hash
  for name, path in paths:
    if name != stale:
      path.parent.mkdir(parents=True, exist_ok=True)
      path.write_bytes(b"\x7fELF")
  assert prebuild.check(train, (90,), out=str(tmp_path)).missing == (stale,)
  assert prebuild.check(train, (80,), out=str(tmp_path)).missing == tuple(modules)  # another arch: none there
  for _, path in paths:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"\x7fELF")
  assert main(["prebuild", "--out", str(tmp_path), "--check", "cartpole"]) == 0
  assert capsys.readouterr().out.strip().splitlines()[-1] == (
    f"prebuild --check: all {len(paths)} files of cartpole for sm_90 are in {cache}"
  )
  meta = next(path for name, path in paths if name == stale and path.suffix == ".meta")
  meta.unlink()  # a binary without its metadata: Warp compiles the module again
  assert prebuild.check(train, (90,), out=str(tmp_path)).missing == (stale,)


def test_parse_takes_arch_and_out_anywhere():
  cmd = parse_prebuild(["--arch", "80", "90", "g1-flat", "--env.nworld", "8", "--out", "/x", "--ptx"])
  assert cmd.arch == (80, 90) and cmd.out == "/x" and cmd.train.task_name == "g1-flat" and cmd.train.env.nworld == 8
  assert cmd.ptx and not parse_prebuild(["cartpole"]).ptx and not cmd.check
  assert parse_prebuild(["cartpole", "--check"]).check
  assert parse_prebuild(["cartpole"]).arch == prebuild.DEFAULT_ARCH


@pytest.mark.parametrize(
  "argv, line",
  [
    (["--arch", "sm90", "cartpole"], "--arch takes CUDA compute capabilities such as 90 (H100, H200), got ['sm90']"),
    (["cartpole", "--out"], "--out takes a folder: the WARP_CACHE_PATH of the GPU runs"),
    (["cartpole", "--env.nworld", "0"], "--env.nworld must be >= 1, got 0"),
  ],
)
def test_bad_options_are_one_line(argv, line, capsys):
  assert main(["prebuild", *argv]) == 2
  assert capsys.readouterr().err.strip().splitlines() == [f"catwarp: error: {line}"]
