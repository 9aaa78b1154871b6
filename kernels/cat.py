"""Constraints as Terminations (paper Eq. 3) on a violation buffer `c` of shape (nworld, ncstr).

c_i^+   = max(0, c_i)
c_max_i <- tau * c_max_i + (1 - tau) * max(1e-6, max_env c_i^+)   (first batch: c_max_i = batch max)
delta   = max_i p_max_i * clip(c_i^+ / c_max_i, 0, 1)
"""

import warp as wp

wp.set_module_options({"enable_backward": False})  # forward only: no adjoint code to compile

CMAX_FLOOR = 1.0e-6


@wp.kernel
def batch_max_kernel(
  # In:
  c_in: wp.array2d(dtype=float),
  # Out:
  batch_max_out: wp.array(dtype=float),
  # In/out:
  violated_inout: wp.array2d(dtype=float),
):
  """Per element: max over worlds of c^+ (atomic, only where c > 0), and each world's count of steps
  with c > 0 in its own row of `violated` (nworld, ncstr), so the count needs no atomic."""
  worldid, i = wp.tid()
  c = c_in[worldid, i]
  if c > 0.0:
    wp.atomic_max(batch_max_out, i, c)
    violated_inout[worldid, i] = violated_inout[worldid, i] + 1.0


@wp.kernel
def cmax_update_kernel(
  # In:
  tau: float,
  # In/out:
  batch_max_inout: wp.array(dtype=float),
  initialized_inout: wp.array(dtype=int),
  c_max_inout: wp.array(dtype=float),
):
  """EMA of the batch maximum; resets the batch maximum for the next step."""
  i = wp.tid()
  m = wp.max(batch_max_inout[i], CMAX_FLOOR)
  if initialized_inout[i] == 0:
    c_max_inout[i] = m
    initialized_inout[i] = 1
  else:
    c_max_inout[i] = tau * c_max_inout[i] + (1.0 - tau) * m
  batch_max_inout[i] = 0.0


@wp.kernel
def delta_kernel(
  # Model:
  ncstr: int,
  p_max: wp.array(dtype=float),
  c_max: wp.array(dtype=float),
  # In:
  c_in: wp.array2d(dtype=float),
  # Out:
  delta_out: wp.array(dtype=float),
):
  """Termination probability of each world (Eq. 3)."""
  worldid = wp.tid()
  delta = float(0.0)
  for i in range(ncstr):
    ratio = wp.clamp(wp.max(c_in[worldid, i], 0.0) / c_max[i], 0.0, 1.0)
    delta = wp.max(delta, p_max[i] * ratio)
  delta_out[worldid] = delta
