"""The push kernel on Warp's CPU device: the schedule's steps, the Bernoulli rate against its mean,
the kicks' size and direction."""

import numpy as np
import pytest
import warp as wp

from catwarp.kernels import pushes as push_k


def run(mode: int, n: int, steps: int, interval: int, strength: float = 0.5, episode_start=None):
  """Launch the kernel `steps` times on n worlds with zero velocities; episode_step counts up from
  episode_start (default 0). Returns pushed (steps, n) and the kicks (steps, n, 2)."""
  episode = wp.array(np.zeros(n, np.int32) if episode_start is None else episode_start, dtype=int, device="cpu")
  counter = wp.zeros(1, dtype=int, device="cpu")
  pushed, kicks = [], []
  for t in range(steps):
    qvel = wp.zeros((n, 6), dtype=float, device="cpu")
    out = wp.zeros((n, 2), dtype=float, device="cpu")  # a metrics table; the kernel writes column 1
    wp.launch(push_k.push_kernel, n, inputs=[mode, interval, strength, 3, 1, counter, episode, qvel, out], device="cpu")
    assert np.all(out.numpy()[:, 0] == 0)
    pushed.append(out.numpy()[:, 1].astype(int))
    kicks.append(qvel.numpy()[:, :2].copy())
    episode.assign(episode.numpy() + 1)
    counter.assign(np.array([t + 1], np.int32))
  return np.array(pushed), np.array(kicks)


def test_schedule_pushes_every_world_every_interval_steps_of_its_episode():
  start = np.array([0, 3, 7, 10], np.int32)
  pushed, kicks = run(push_k.PUSH_SCHEDULE, 4, 25, interval=10, episode_start=start)
  for w in range(4):
    want = [t for t in range(25) if (start[w] + t) > 0 and (start[w] + t) % 10 == 0]
    assert np.flatnonzero(pushed[:, w]).tolist() == want
  assert np.all(kicks[pushed == 0] == 0) and np.all(np.linalg.norm(kicks[pushed == 1], axis=1) > 0)


def test_bernoulli_rate_matches_its_mean_and_kicks_are_bounded_and_isotropic():
  n, steps, interval, strength = 2000, 100, 25, 0.8
  pushed, kicks = run(push_k.PUSH_BERNOULLI, n, steps, interval, strength)
  p, trials = 1 / interval, n * steps
  assert pushed.mean() == pytest.approx(p, abs=4 * np.sqrt(p * (1 - p) / trials))  # 4 sigma
  assert pushed.sum(0).std() > 0  # worlds differ: not a schedule in disguise
  k = kicks[pushed == 1]
  speed = np.linalg.norm(k, axis=1)
  assert speed.max() <= strength + 1e-6 and speed.mean() == pytest.approx(strength / 2, abs=0.03)
  angle = np.arctan2(k[:, 1], k[:, 0])
  hist = np.histogram(angle, bins=8, range=(-np.pi, np.pi))[0]
  assert hist.min() > 0.75 * hist.mean()  # every direction
  assert np.all(kicks[pushed == 0] == 0)


def test_off_pushes_nothing():
  pushed, kicks = run(push_k.PUSH_OFF, 64, 30, interval=1)
  assert pushed.sum() == 0 and np.all(kicks == 0)
