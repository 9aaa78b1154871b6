"""A fresh process's first PPO update with torch.compile on, on the CPU, and Dynamo's split of it:
run twice (the second finds the inductor cache the first filled) to see a warm cache's first update.

  TORCHINDUCTOR_CACHE_DIR=/tmp/ic python3 bench/results/h100_20261225_0549/first_update_cpu.py

The rollout has g1-rough's lin-vel shapes (52 actor, 123 critic observations, 12 actions), 24 x 256.
"""

import pathlib
import sys
import time

t_start = time.perf_counter()
ROOT = pathlib.Path(__file__).resolve().parents[3]
sys.path[:0] = [str(ROOT), str(ROOT / "bench")]

import torch  # noqa: E402
from torch._dynamo.utils import compile_times  # noqa: E402
from update_profile import synthetic_rollout  # noqa: E402

from catwarp.config import AccelConfig, PPOConfig  # noqa: E402
from catwarp.modules import ActorCritic  # noqa: E402
from catwarp.ppo import PPO  # noqa: E402

t_imports = time.perf_counter()
cfg, dims, device = PPOConfig(), (52, 123, 12), torch.device("cpu")
rollout = synthetic_rollout(24, 256, *dims, device)
policy = ActorCritic(*dims, cfg.actor_hidden, cfg.critic_hidden, cfg.init_std)
ppo = PPO(policy, cfg, device, accel=AccelConfig(compile="on"))
t_built = time.perf_counter()
last = torch.zeros(256)
t0 = time.perf_counter()
ppo.update(rollout, last, 0.0)
t1 = time.perf_counter()
ppo.update(rollout, last, 0.0)
t2 = time.perf_counter()
print(f"imports {t_imports - t_start:.2f} s, build {t_built - t_imports:.2f} s, "
      f"first update {t1 - t0:.2f} s, second {t2 - t1:.3f} s")  # fmt: skip
print(compile_times(repr="str", aggregate=True))
