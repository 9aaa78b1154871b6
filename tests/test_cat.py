"""CaT: delta (Eq. 3), the c_max moving average and the p_max curricula against numpy."""

import numpy as np
import pytest
import warp as wp

from catwarp.cat import late_ramp, p_max_vector, soft_p_max
from catwarp.config import CaTConfig
from catwarp.kernels import cat as cat_k
from catwarp.kernels.constraints import Layout, Term
from tests.helpers import f32, launch


def np_cmax(c_max, initialized, c, tau):
  batch = np.maximum(np.where(c > 0, c, 0).max(0), cat_k.CMAX_FLOOR)
  return np.where(initialized, tau * c_max + (1 - tau) * batch, batch)


def np_delta(c, c_max, p_max):
  return (p_max * np.clip(np.maximum(c, 0) / c_max, 0, 1)).max(1)


def test_cmax_ema_and_delta_match_numpy():
  rng = np.random.default_rng(0)
  tau = 0.95
  c_np = [rng.normal(size=(5, 4)).astype(np.float32) for _ in range(3)]
  c_np[0][:, 2] = -1.0  # element never violated: c_max stays at the floor
  p_max = np.array([1.0, 0.25, 0.05, 0.1], np.float32)
  c_max, init = wp.zeros(4, dtype=float, device="cpu"), wp.zeros(4, dtype=int, device="cpu")
  batch, count = wp.zeros(4, dtype=float, device="cpu"), wp.zeros((5, 4), dtype=float, device="cpu")
  delta = wp.zeros(5, dtype=float, device="cpu")
  ref_cmax, ref_init = np.zeros(4), np.zeros(4, bool)
  ref_count = np.zeros((5, 4))  # violated steps of each (world, element)
  for c_step in c_np:
    c = f32(c_step)
    launch(cat_k.batch_max_kernel, (5, 4), [c, batch, count])
    launch(cat_k.cmax_update_kernel, 4, [tau, batch, init, c_max])
    launch(cat_k.delta_kernel, 5, [4, f32(p_max), c_max, c, delta])
    ref_cmax = np_cmax(ref_cmax, ref_init, c_step, tau)
    ref_init[:] = True
    ref_count += c_step > 0
    np.testing.assert_allclose(c_max.numpy(), ref_cmax, rtol=1e-5)
    np.testing.assert_allclose(delta.numpy(), np_delta(c_step, ref_cmax, p_max), rtol=1e-5, atol=1e-7)
    assert np.all(batch.numpy() == 0)  # reset for the next step
  np.testing.assert_array_equal(count.numpy(), ref_count)


def test_delta_hand_example():
  # one world, two constraints: c = (0.5, 3.0), c_max = (1, 2), p_max = (1, 0.25)
  # -> max(1 * 0.5, 0.25 * clip(1.5)) = max(0.5, 0.25) = 0.5
  delta = wp.zeros(1, dtype=float, device="cpu")
  launch(cat_k.delta_kernel, 1, [2, f32([1.0, 0.25]), f32([1.0, 2.0]), f32([[0.5, 3.0]]), delta])
  assert delta.numpy()[0] == pytest.approx(0.5)
  launch(cat_k.delta_kernel, 1, [2, f32([1.0, 0.25]), f32([1.0, 2.0]), f32([[-0.5, 3.0]]), delta])
  assert delta.numpy()[0] == pytest.approx(0.25)


def test_p_max_curricula():
  cfg = CaTConfig()
  assert soft_p_max(cfg, 0.0) == pytest.approx(0.05)
  assert soft_p_max(cfg, 1.0) == pytest.approx(0.25)
  # halfway in expected time to termination: 1 / ((20 + 4) / 2) = 1 / 12
  assert soft_p_max(cfg, 0.5) == pytest.approx(1 / 12)
  assert late_ramp(cfg, 0.1) == 0.0 and late_ramp(cfg, 0.45) == pytest.approx(0.5) and late_ramp(cfg, 0.9) == 1.0
  layout = Layout((Term("hard", 2, hard=True), Term("soft", 1, hard=False), Term("late", 1, hard=False, late=True)))
  np.testing.assert_allclose(p_max_vector(layout, cfg, 0.1), [1, 1, soft_p_max(cfg, 0.1), 0], rtol=1e-6)
  np.testing.assert_allclose(
    p_max_vector(layout, cfg, 0.45), [1, 1, soft_p_max(cfg, 0.45), soft_p_max(cfg, 0.45) / 2], rtol=1e-6
  )


def test_config_validation_names_the_field():
  with pytest.raises(ValueError, match="cat.tau"):
    CaTConfig(tau=1.5).validate()
