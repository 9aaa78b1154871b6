"""What several test files build: Warp arrays and launches on the CPU device, and the kernels'
structs for hand-made worlds (a free base and two hinges: qpos 7, 8; qvel 6, 7; actuators 0, 1)."""

import importlib.util
import pathlib
import sys

import numpy as np
import warp as wp

from catwarp.kernels import feet as feet_k
from catwarp.kernels import locomotion as loco_k
from catwarp.kernels.layout import make_struct

CPU = "cpu"

DATA = pathlib.Path(__file__).parent / "data"
WALKING_G1 = DATA / "g1_flat_walking" / "model.pt"
"""A g1-flat policy that walks (240 s on an H200, seed 0; it passed the evaluation suite there)."""

# a terrain grid small enough for the CPU: 3 levels of 2 m tiles at 10 cm
SMALL = dict(levels=3, tile_size=2.0, resolution=0.1, platform=0.5, border=1.0, perlin_cell=0.5, checker_cell=0.25,
             blocks_n=5, blocks_size_lo=0.2, blocks_size_hi=0.6, stairs_width=0.2)  # fmt: skip


def launch(kernel, dim, inputs):
  wp.launch(kernel, dim=dim, inputs=inputs, device=CPU)


def f32(x, dtype=float):
  return wp.array(np.asarray(x, np.float32), dtype=dtype, device=CPU)


def i32(x, dtype=int):
  return wp.array(np.asarray(x, np.int32), dtype=dtype, device=CPU)


def joints(q0=(0.0, 0.0), lo=(0.0, 0.0), hi=(0.0, 0.0), tau_lim=(0.0, 0.0), qd_lim=(0.0, 0.0)):
  """The two hinges as PolicyJoints."""
  arrays = {"q0": q0, "q_lower": lo, "q_upper": hi, "tau_lim": tau_lim, "qdot_lim": qd_lim}
  return make_struct(
    loco_k.PolicyJoints,
    n=2,
    qadr=i32([7, 8]),
    dadr=i32([6, 7]),
    actid=i32([0, 1]),
    **{k: f32(v) for k, v in arrays.items()},
  )


def gait(offsets):
  return make_struct(loco_k.Gait, nfeet=len(offsets), phase_offset=f32(offsets))


def feet(nworld, nfeet, **given):
  """A FeetState with the given (nworld, nfeet) buffers, the others zero."""
  state = feet_k.feet_state(nworld, nfeet, device=CPU)
  for name, value in given.items():
    getattr(state, name).assign(np.asarray(value, getattr(state, name).numpy().dtype))
  return state


def reversed_layout(layout):
  """The same blocks in the opposite order: a kernel must write every named value where this says."""
  return layout.reordered([t.name for t in reversed(layout.terms)])


def bench_module(name: str):
  """bench/NAME.py as the module NAME, registered in sys.modules before it runs: its dataclasses
  resolve their string annotations there (a worker that had not imported it otherwise fails)."""
  path = pathlib.Path(__file__).parents[1] / "bench" / f"{name}.py"
  if str(path.parent) not in sys.path:
    sys.path.insert(0, str(path.parent))
  spec = importlib.util.spec_from_file_location(name, path)
  mod = importlib.util.module_from_spec(spec)
  sys.modules[name] = mod
  spec.loader.exec_module(mod)
  return mod
