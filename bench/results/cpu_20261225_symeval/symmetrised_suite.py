"""The terrain suite of a g1-rough checkpoint's actor as trained (`raw`) or symmetrised at test time
(`sym`: mu_sym(s) = (mu(s) + M_a mu(M_s s)) / 2, which mirrors exactly since M_s and M_a are
involutions), on Warp's CPU device with a small suite. Run from the checkout root:

  python bench/results/cpu_20261225_symeval/symmetrised_suite.py CHECKPOINT raw|sym OUT.json
"""

import json
import sys

import torch

from catwarp.evaluate import env_and_policy_from_checkpoint
from catwarp.records import environment_facts
from catwarp.suite import SuiteConfig
from catwarp.symmetry import task_mirror

ckpt, mode, out = sys.argv[1], sys.argv[2], sys.argv[3]
cfg = SuiteConfig(tile_trials=4, trials=8, protocol_trials=8, duration_s=12.0)
env, pol = env_and_policy_from_checkpoint(
  ckpt, lambda t: t.suite_worlds(cfg), "cpu", cfg.seed, episode_length_s=cfg.duration_s + 1.0,
  resample_s=cfg.duration_s + 1.0,
)  # fmt: skip
mirror = task_mirror(env.task, env.mjm, env.torch_device)


class Symmetrised:
  def mu(self, obs):
    return 0.5 * (pol.mu(obs) + mirror.act(pol.mu(mirror.obs(obs))))


with torch.inference_mode():
  result = env.task.run_suite(env, Symmetrised() if mode == "sym" else pol, cfg)
with open(out, "w") as f:
  json.dump({"checkpoint": ckpt, "mode": mode, "measured": environment_facts(), **result}, f)
print(mode, result["passed"])
