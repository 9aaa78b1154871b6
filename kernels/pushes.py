"""Pushes during training (paper Sec. IV-E compares the two schedules): a horizontal kick of random
direction and of a magnitude uniform in [0, strength] m/s, added to the base's linear velocity,
either on a fixed schedule (every world every `interval` steps of its episode) or by a Bernoulli
trial per world per step with probability 1 / interval (the same mean rate)."""

import warp as wp

wp.set_module_options({"enable_backward": False})  # forward only: no adjoint code to compile

PUSH_OFF = wp.constant(0)
PUSH_SCHEDULE = wp.constant(1)
PUSH_BERNOULLI = wp.constant(2)
MODES = ("off", "schedule", "bernoulli")
TWO_PI = wp.constant(6.2831855)


@wp.kernel
def push_kernel(
  # Model:
  mode: int,
  interval_steps: int,
  strength: float,
  seed: int,
  pushed_col: int,
  # Data in:
  step_counter_in: wp.array(dtype=int),
  episode_step_in: wp.array(dtype=int),
  # In/out:
  qvel_inout: wp.array2d(dtype=float),
  # Out:
  pushed_out: wp.array2d(dtype=float),
):
  """Per world (nworld,): whether it is pushed this step (pushed_out[w, pushed_col] 1 or 0: the
  task's metrics), and if so the kick added to qvel[0:2] (the free joint's world-frame linear
  velocity)."""
  w = wp.tid()
  rng = wp.rand_init(seed + 15485863 * step_counter_in[0], 3 * w + 1)
  push = False
  if mode == PUSH_SCHEDULE:
    s = episode_step_in[w]
    push = s > 0 and s % interval_steps == 0
  elif mode == PUSH_BERNOULLI:
    push = wp.randf(rng) * float(interval_steps) < 1.0
  pushed_out[w, pushed_col] = float(int(push))
  if push:
    a = TWO_PI * wp.randf(rng)
    v = strength * wp.randf(rng)
    qvel_inout[w, 0] = qvel_inout[w, 0] + v * wp.cos(a)
    qvel_inout[w, 1] = qvel_inout[w, 1] + v * wp.sin(a)
