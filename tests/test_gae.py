"""CaT-GAE (Eq. 2) against values worked out by hand."""

import pytest
import torch

from catwarp.gae import cat_gae


def run(rewards, values, last, terminal, delta, dones, timeouts, gamma=0.5, lam=0.5):
  t = lambda x: torch.tensor(x, dtype=torch.float32).reshape(-1, 1)  # noqa: E731
  adv, ret = cat_gae(
    t(rewards), t(values), torch.tensor([last]), t(terminal), t(delta), t(dones), t(timeouts), gamma, lam
  )
  return adv.flatten().tolist(), ret.flatten().tolist()


def test_no_delta_is_plain_gae():
  # gamma = lam = 0.5, r = (1, 1), V = (0, 0), V(s_2) = 2
  # TD_1 = 1 + 0.5 * 2 - 0 = 2;  A_1 = 2
  # TD_0 = 1 + 0.5 * 0 - 0 = 1;  A_0 = 1 + 0.25 * 2 = 1.5
  adv, ret = run([1, 1], [0, 0], 2.0, [0, 0], [0, 0], [0, 0], [0, 0])
  assert adv == pytest.approx([1.5, 2.0])
  assert ret == pytest.approx([1.5, 2.0])


def test_delta_scales_reward_bootstrap_and_trace_once():
  # delta = (0.5, 0.2), r = (1, 1), V = (1, 1), V(s_2) = 2, gamma = lam = 0.5
  # TD_1 = 0.8 * (1 + 0.5 * 2) - 1 = 0.6;               A_1 = 0.6
  # TD_0 = 0.5 * (1 + 0.5 * 1) - 1 = -0.25;             A_0 = -0.25 + 0.25 * 0.5 * 0.6 = -0.175
  adv, ret = run([1, 1], [1, 1], 2.0, [0, 0], [0.5, 0.2], [0, 0], [0, 0])
  assert adv == pytest.approx([-0.175, 0.6])
  assert ret == pytest.approx([0.825, 1.6])


def test_fall_cuts_bootstrap_and_trace():
  # step 0 ends with a fall: TD_0 = 1 - 0 = 1 (no bootstrap); A_0 = 1 (trace cut)
  # step 1 (new episode): TD_1 = 1 + 0.5 * 4 - 1 = 2
  adv, _ = run([1, 1], [0, 1], 4.0, [0, 0], [0, 0], [1, 0], [0, 0])
  assert adv == pytest.approx([1.0, 2.0])


def test_timeout_bootstraps_terminal_value_with_delta():
  # step 0 times out with V(s_terminal) = 3, delta_0 = 0.5:
  # TD_0 = 0.5 * (1 + 0.5 * 3) - 0 = 1.25; A_0 = 1.25 (trace cut at the episode end)
  adv, _ = run([1, 0], [0, 0], 10.0, [3, 0], [0.5, 0], [1, 0], [1, 0])
  assert adv[0] == pytest.approx(1.25)
  assert adv[1] == pytest.approx(5.0)  # 0 + 0.5 * 10 - 0
