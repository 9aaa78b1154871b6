"""The three g1-rough policies of cpu_20261225_asym: mean ||mu(s)||, mean ||mu(s) - M_a mu(M_s s)||
and the five joints with the largest mean |difference|, over steps 50-150 of 32 worlds of g1-rough
walking at 0.6 m/s (deterministic actors). Run from the checkout root; the checkpoints are not
committed (see README.md)."""

import torch

from catwarp.evaluate import env_and_policy_from_checkpoint
from catwarp.symmetry import task_mirror

POLICIES = [
  ("base2319", ".whl/rough_1224h/rough.pt"),
  ("linvel_s0", ".whl/linvel_1225/ttw_rough/runs/seed0_budget600/model.pt"),
  ("linvel_s1", ".whl/linvel_1225/ttw_rough/runs/seed1_budget600/model.pt"),
]

for name, ckpt in POLICIES:
  env, pol = env_and_policy_from_checkpoint(ckpt, 32, "cpu", command=(0.6, 0.0, 0.0))
  m = task_mirror(env.task, env.mjm, env.torch_device)
  obs = env.view("obs")
  env.reset()
  mu_norm = diff_norm = 0.0
  per_joint = torch.zeros(env.task.num_actions)
  with torch.inference_mode():
    for t in range(150):
      mu = pol.mu(obs)
      diff = mu - m.act(pol.mu(m.obs(obs)))
      if t >= 50:
        mu_norm += mu.norm(dim=-1).mean().item()
        diff_norm += diff.norm(dim=-1).mean().item()
        per_joint += diff.abs().mean(0)
      env.step(mu)
  top = torch.topk(per_joint / 100, 5)
  joints = [(env.task.joints[i], round(v, 3)) for v, i in zip(top.values.tolist(), top.indices.tolist())]
  print(name, "mean ||mu||", round(mu_norm / 100, 3), "mean ||mu - M_a mu(M_s s)||", round(diff_norm / 100, 3),
        "ratio", round(diff_norm / mu_norm, 3), "largest per joint", joints)  # fmt: skip
