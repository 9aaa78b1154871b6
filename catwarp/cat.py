"""CaT curricula on the host: p_max per constraint element and the clearance ramp (paper Sec. IV-C)."""

from __future__ import annotations

import numpy as np

from catwarp.config import CaTConfig
from catwarp.kernels.constraints import Layout


def late_ramp(cfg: CaTConfig, progress: float) -> float:
  """0 before late_start, 1 after late_end, linear in between."""
  return float(np.clip((progress - cfg.late_start) / (cfg.late_end - cfg.late_start), 0.0, 1.0))


def soft_p_max(cfg: CaTConfig, progress: float) -> float:
  """Soft p_max from start to end, interpolating the expected time to termination 1/p."""
  inv = 1.0 / cfg.soft_p_max_start + float(np.clip(progress, 0.0, 1.0)) * (
    1.0 / cfg.soft_p_max_end - 1.0 / cfg.soft_p_max_start
  )
  return 1.0 / inv


def p_max_vector(layout: Layout, cfg: CaTConfig, progress: float) -> np.ndarray:
  """p_max of every element of c, shape (ncstr,): 1 for hard, curriculum for soft, ramped for late."""
  out = np.empty(layout.size, np.float32)
  soft = soft_p_max(cfg, progress)
  ramp = late_ramp(cfg, progress)
  i = 0
  for t in layout.terms:
    p = 1.0 if t.hard else soft * (ramp if t.late else 1.0)
    out[i : i + t.size] = p
    i += t.size
  return out
