"""Where the PPO update's milliseconds go, on synthetic rollouts (no simulator needed).

  python3 bench/update_profile.py --nworld 4096 8192 --out bench/results/update_profile.json

For each variant (sets of AccelConfig switches) it times the update (ms per update, the median of
--updates updates after two warm-up ones, which on CUDA capture its graph) and, on CUDA, lists the
first variant's kernels by total GPU time from one eager update under torch.profiler. The rollout has the shapes of a
task (g1-flat's by default: 49 observations for actor and critic, 12 actions); its contents are random,
which does not change the work an update does.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
import time

import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from catwarp.config import AccelConfig, PPOConfig  # noqa: E402
from catwarp.modules import ActorCritic  # noqa: E402
from catwarp.ppo import PPO, Rollout  # noqa: E402
from catwarp.records import write_json  # noqa: E402

VARIANTS = {  # AccelConfig fields over the defaults (compiled on CUDA, fused Adam, float32 with TF32, aligned inputs)
  "defaults": {},
  "compile": dict(compile="on"),
  "compile+bf16": dict(compile="on", bf16=True),
  "compile-unaligned": dict(compile="on", align_inputs=False),
  "eager": dict(compile="off"),
  "eager-unaligned": dict(compile="off", align_inputs=False),
  "foreach-adam": dict(compile="off", fused_adam=False),
}


def synthetic_rollout(horizon: int, n: int, num_obs: int, num_critic_obs: int, num_actions: int, device) -> Rollout:
  """Random experience of the right shapes: (T, N, ...) tensors, a few dones and time-outs."""
  r = Rollout.empty(horizon, n, num_obs, num_critic_obs, num_actions, device)
  g = torch.Generator(device=device).manual_seed(0)
  for f in ("obs", "critic_obs", "actions", "mu", "values", "terminal_values"):
    getattr(r, f).normal_(generator=g)
  r.log_probs.copy_(-0.5 * r.actions.pow(2).sum(-1))
  r.rewards.uniform_(0.0, 1.0, generator=g)
  r.delta.uniform_(0.0, 0.05, generator=g)
  r.dones.copy_((torch.rand(r.dones.shape, generator=g, device=device) < 0.01).float())
  r.timeouts.copy_(r.dones * (torch.rand(r.dones.shape, generator=g, device=device) < 0.5).float())
  return r


def _sync(device: torch.device) -> None:
  if device.type == "cuda":
    torch.cuda.synchronize(device)


def _warm_ppo(
  cfg: PPOConfig, accel: AccelConfig, rollout: Rollout, dims: tuple[int, int, int], device
) -> tuple[PPO, torch.Tensor, float]:
  """A fresh policy and PPO after two updates (eager, which creates Adam's state and compiles; then,
  with the graph on, its capture): (ppo, V(s_T) zeros (N,), seconds the two took)."""
  torch.manual_seed(0)
  policy = ActorCritic(*dims, cfg.actor_hidden, cfg.critic_hidden, cfg.init_std).to(device)
  ppo = PPO(policy, cfg, device, accel=accel)
  last = torch.zeros(rollout.rewards.shape[1], device=device)
  t0 = time.perf_counter()
  for _ in range(2):
    ppo.update(rollout, last, 0.0)
  _sync(device)
  return ppo, last, time.perf_counter() - t0


def time_variant(
  cfg: PPOConfig, accel: AccelConfig, rollout: Rollout, dims: tuple[int, int, int], updates: int, device
) -> dict:
  ppo, last, warm_s = _warm_ppo(cfg, accel, rollout, dims, device)
  times = []
  for _ in range(updates):
    _sync(device)
    t0 = time.perf_counter()
    ppo.update(rollout, last, 0.0)
    _sync(device)
    times.append(time.perf_counter() - t0)
  times.sort()
  mb = min(cfg.minibatch_size, rollout.rewards.numel())
  steps = cfg.epochs * (rollout.rewards.numel() // mb)
  med = times[len(times) // 2]
  return {
    "update_ms": 1e3 * med,
    "ms_per_minibatch_step": 1e3 * med / steps,
    "minibatch_steps": steps,
    "warmup_s": warm_s,
    "graph": ppo.captured,
  }


def kernel_table(
  cfg: PPOConfig, accel: AccelConfig, rollout: Rollout, dims: tuple[int, int, int], device, top: int
) -> list[dict]:
  """One eager update (no graph) under torch.profiler: kernels by total GPU time."""
  from torch.profiler import ProfilerActivity, profile

  ppo, last, _ = _warm_ppo(cfg, dataclasses.replace(accel, cuda_graph_update=False), rollout, dims, device)
  with profile(activities=[ProfilerActivity.CUDA]) as prof:
    ppo.update(rollout, last, 0.0)
    _sync(device)
  rows = []
  for e in prof.key_averages():
    t = getattr(e, "device_time_total", None) or getattr(e, "cuda_time_total", 0.0)
    if t > 0:
      rows.append({"name": e.key[:120], "count": e.count, "gpu_ms": t / 1e3})
  rows.sort(key=lambda r: -r["gpu_ms"])
  return rows[:top]


def main(argv: list[str] | None = None) -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--nworld", type=int, nargs="+", default=[4096, 8192])
  p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
  p.add_argument("--dims", type=int, nargs=3, default=[49, 49, 12], metavar=("OBS", "CRITIC_OBS", "ACTIONS"))
  p.add_argument("--updates", type=int, default=10)
  p.add_argument("--top", type=int, default=30)
  p.add_argument("--device", default="cuda:0" if torch.cuda.is_available() else "cpu")
  p.add_argument("--out", default="bench/results/update_profile.json")
  a = p.parse_args(argv)
  if a.updates < 1 or any(n < 1 for n in a.nworld) or min(a.dims) < 1:
    p.error("--updates, --nworld and --dims must be >= 1")
  device = torch.device(a.device)
  if device.type == "cuda" and not torch.cuda.is_available():
    p.error(f"--device {a.device}: no CUDA device here")
  torch.backends.cuda.matmul.allow_tf32 = True  # as AccelConfig.tf32 (default on) has the Runner do
  torch.backends.cudnn.allow_tf32 = True
  base = PPOConfig()
  name = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
  out = {
    "device": name, "torch": torch.__version__, "dims": a.dims, "ppo": dataclasses.asdict(base),
    "accel": dataclasses.asdict(AccelConfig()), "results": [],
  }  # fmt: skip
  for n in a.nworld:
    rollout = synthetic_rollout(base.horizon, n, *a.dims, device)
    row = {"nworld": n, "variants": {}}
    for name in a.variants:
      accel = AccelConfig(**VARIANTS[name])
      row["variants"][name] = time_variant(base, accel, rollout, tuple(a.dims), a.updates, device)
      print(
        n, name, {k: round(v, 3) if isinstance(v, float) else v for k, v in row["variants"][name].items()}, flush=True
      )
    row["kernels"] = None
    if device.type == "cuda":
      first = AccelConfig(**VARIANTS[a.variants[0]])
      row["kernels"] = kernel_table(base, first, rollout, tuple(a.dims), device, a.top)
      total = sum(r["gpu_ms"] for r in row["kernels"])
      print(f"{n}: top kernels of one eager '{a.variants[0]}' update ({total:.1f} ms in these):")
      for r in row["kernels"]:
        print(f"  {r['gpu_ms']:8.3f} ms {r['count']:5d}x  {r['name']}")
    out["results"].append(row)
  print(f"wrote {write_json(a.out, out)}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
