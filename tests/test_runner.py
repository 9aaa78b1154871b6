"""Runner.collect: what the rollout stores, against a shadow policy stepped by hand (CPU)."""

import copy

import torch

from catwarp.config import AccelConfig, CaTConfig, EnvConfig, PPOConfig, RunConfig
from catwarp.env import Env
from catwarp.runner import Runner
from catwarp.tasks import make_task


def test_collect_stores_the_values_of_each_step_and_bootstraps_time_outs(tmp_path):
  """The critic runs once after the last step, over inputs normalised step by step: every V(s_t),
  V(s_terminal) of the timed-out worlds and V(s_T) must equal the critic applied at that step."""
  # 0.1 s episodes of 0.02 s steps: every world times out within the horizon, some more than once
  env = Env(
    make_task("cartpole"), EnvConfig(nworld=16, decimation=2, episode_length_s=0.1, device="cpu", seed=1), CaTConfig()
  )
  torch.manual_seed(0)
  runner = Runner(env, PPOConfig(horizon=12), RunConfig(console=False, log_dir=str(tmp_path)))
  # Kick the normaliser off its initial state, so that per-step and end-of-rollout statistics differ.
  runner.policy.critic_obs_norm.update(5.0 + 3.0 * torch.randn(64, env.task.num_critic_obs))
  shadow = copy.deepcopy(runner.policy)
  views, r = runner.collector.views, runner.rollout
  terminal = []  # s_terminal (N, ncobs) and the timeout mask as the env left them after each step
  original_record = runner.collector._record

  def record(t):
    terminal.append((views["terminal_obs"].clone(), views["timeout"].clone()))
    original_record(t)

  runner.collector._record = record
  last = runner.collect()
  assert r.timeouts.sum() >= 16, "the test needs time-outs to check their bootstrap"
  for t in range(r.obs.shape[0]):
    shadow.update_normalizers(r.obs[t], r.critic_obs[t])
    torch.testing.assert_close(r.values[t], shadow.value(r.critic_obs[t]), msg=f"V(s_t), step {t}")
    s_term, timeout = terminal[t]
    want = shadow.value(s_term) * timeout.float()
    torch.testing.assert_close(r.terminal_values[t], want, msg=f"V(s_terminal), step {t}")
    assert torch.all(r.terminal_values[t][timeout == 0] == 0)
  torch.testing.assert_close(last, shadow.value(views["critic_obs"]), msg="V(s_T)")
  # The statistics moved during the rollout: the end-of-rollout normaliser gives other values, so the
  # checks above tell per-step normalisation from a single one at the end.
  assert not torch.allclose(runner.policy.value(r.critic_obs[0]), r.values[0], atol=1e-3)
  torch.testing.assert_close(runner.policy.critic_obs_norm.mean, shadow.critic_obs_norm.mean)


def test_compiled_policy_step_collects_what_the_eager_one_does(tmp_path):
  """--accel.compile on also compiles the policy half-step (normaliser update, actor, sampling, log pi,
  critic-input normalisation): two collects from the same seeds must store the same rollout."""
  runs = []
  for compiled in (False, True):
    env = Env(
      make_task("cartpole"), EnvConfig(nworld=8, decimation=2, episode_length_s=0.1, device="cpu", seed=2), CaTConfig()
    )
    torch.manual_seed(0)
    runner = Runner(
      env,
      PPOConfig(horizon=6),
      RunConfig(console=False, log_dir=str(tmp_path)),
      accel=AccelConfig(compile="on" if compiled else "off"),
    )
    for _ in range(2):
      last = runner.collect()
    runs.append((runner, last.clone()))
  (eager, last_e), (comp, last_c) = runs
  comp, eager = comp.collector, eager.collector  # the rollout is the collector's
  assert comp._policy_step is not comp._policy_maths and eager._policy_step == eager._policy_maths
  close = torch.testing.assert_close
  for name in ("obs", "actions", "mu", "log_probs", "values", "terminal_values", "rewards"):
    close(getattr(comp.rollout, name), getattr(eager.rollout, name), rtol=1e-4, atol=1e-5, msg=name)
  close(last_c, last_e, rtol=1e-4, atol=1e-5)
  for norm in ("obs_norm", "critic_obs_norm"):
    a, b = getattr(comp.policy, norm), getattr(eager.policy, norm)
    assert float(a.count) == float(b.count) == 2 * 6 * 8
    close(a.mean, b.mean)
    close(a.var, b.var)
