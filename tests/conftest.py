"""Tests run on Warp's CPU device with tiny worlds."""

import os

os.environ.setdefault("CUDA_VISIBLE_DEVICES", "")
# Under pytest-xdist (the README's `-n auto`) the workers share the cores: each worker, and each process
# a test starts, gets one OpenMP thread, so that two workers on two cores do not run four spinning threads.
WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
if WORKERS > 1:
  os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest  # noqa: E402
import torch  # noqa: E402
import warp as wp  # noqa: E402

import catwarp  # noqa: E402, F401  (quiets Warp's module-load log)

wp.init()
torch.set_num_threads(max(1, 2 // WORKERS))

CPU = "cpu"


def pytest_collection_modifyitems(config, items):
  """CATWARP_REQUIRE_CUDA=1 (bench/gpu_evidence.sh's tests phase) turns the CUDA-only tests' skip
  into an error when no CUDA device is visible: on the GPU machine they must run, not pass silently."""
  if os.environ.get("CATWARP_REQUIRE_CUDA") == "1" and not (torch.cuda.is_available() and wp.is_cuda_available()):
    raise pytest.UsageError(
      "CATWARP_REQUIRE_CUDA=1 but no CUDA device is visible: this conftest hides the GPU unless "
      "CUDA_VISIBLE_DEVICES is set (e.g. CUDA_VISIBLE_DEVICES=0)"
    )


@pytest.hookimpl(optionalhook=True)  # pytest-xdist's hook: without the plugin (`-p no:xdist`, a bare GPU image) unused
def pytest_xdist_auto_num_workers(config):
  """`-n auto`: a worker per core, at most 4 (each worker builds its own robots and loads its own kernels)."""
  return max(1, min(4, len(os.sched_getaffinity(0))))


@pytest.fixture(scope="session")
def g1_model():
  from catwarp.robots import g1

  return g1.build_model()
