"""Peer benchmark: mjlab's G1 velocity task, trained by its own rsl-rl runner, in env-steps/s.

Runs in a Python environment that has mjlab (see stage_mjlab.sh); it never imports catwarp, and
catwarp never depends on mjlab. For each nworld it builds the task as mjlab registers it
(`Mjlab-Velocity-Flat-Unitree-G1`, mjlab's own env, sim and PPO settings), runs warm-up iterations,
then times `runner.learn` over `iterations` PPO iterations (rollout + update, no logging or
checkpoints, the same as catwarp's training stage) and writes JSON.

  python bench/peers/mjlab_g1.py --nworld 4096 8192 --out /tmp/mjlab.json
"""

from __future__ import annotations

import dataclasses
import importlib.abc
import importlib.machinery
import importlib.metadata
import importlib.util
import json
import os
import pathlib
import sys
import time
import types

# Imported by mjlab or rsl-rl at module level but used only for video, W&B logging and notebooks;
# where they are not installed (the GPU machine gets no 65 MB ffmpeg binary), a do-nothing
# placeholder stands in (mjlab points mediapy at ffmpeg when it is imported). The JSON lists them.
OPTIONAL = ("wandb", "imageio_ffmpeg", "mediapy", "IPython")


class _Nothing:
  """Any attribute or call gives another _Nothing; false in a condition."""

  def __getattr__(self, attr):
    return _Nothing()

  def __call__(self, *a, **k):
    return _Nothing()

  def __bool__(self):
    return False


class _Placeholder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
  """Last on sys.meta_path: only names that no real finder resolves reach it."""

  def find_spec(self, name, path, target=None):
    if name.split(".")[0] in OPTIONAL:
      return importlib.machinery.ModuleSpec(name, self, is_package=True)
    return None

  def create_module(self, spec):
    mod = types.ModuleType(spec.name)
    mod.__path__ = []
    mod.__file__ = os.devnull  # inspect (torch.compile, tyro) wants a file
    mod.__getattr__ = lambda attr: _Nothing()
    return mod

  def exec_module(self, module):
    pass


@dataclasses.dataclass
class Peer:
  """Training throughput of mjlab's G1 velocity task."""

  nworld: tuple[int, ...] = (4096, 8192)
  """World counts (mjlab's num_envs)."""
  iterations: int = 10
  """PPO iterations timed per world count."""
  warmup: int = 3
  """Untimed iterations first (kernel compilation, graph capture)."""
  task: str = "Mjlab-Velocity-Flat-Unitree-G1"
  """mjlab task id."""
  device: str = "cuda:0"
  out: str = "bench/results/peer_mjlab.json"


def _sync(device: str) -> None:
  import torch

  if device.startswith("cuda"):
    torch.cuda.synchronize(device)


def measure(cfg: Peer, nworld: int) -> dict:
  from mjlab.envs import ManagerBasedRlEnv
  from mjlab.rl import MjlabOnPolicyRunner, RslRlVecEnvWrapper
  from mjlab.tasks.registry import load_env_cfg, load_rl_cfg, load_runner_cls

  env_cfg, agent_cfg = load_env_cfg(cfg.task), load_rl_cfg(cfg.task)
  env_cfg.scene.num_envs = nworld
  t0 = time.perf_counter()
  env = ManagerBasedRlEnv(cfg=env_cfg, device=cfg.device)
  vec = RslRlVecEnvWrapper(env, clip_actions=agent_cfg.clip_actions)
  runner_cls = load_runner_cls(cfg.task) or MjlabOnPolicyRunner
  runner = runner_cls(vec, dataclasses.asdict(agent_cfg), None, cfg.device)  # log_dir None: no logs, no saves
  build_s = time.perf_counter() - t0
  times: list[tuple[float, float]] = []
  log = runner.logger.log

  def record(*args, collect_time, learn_time, **kw):
    times.append((collect_time, learn_time))
    return log(*args, collect_time=collect_time, learn_time=learn_time, **kw)

  runner.logger.log = record
  t0 = time.perf_counter()
  runner.learn(num_learning_iterations=cfg.warmup, init_at_random_ep_len=True)
  _sync(cfg.device)
  warmup_s = time.perf_counter() - t0
  times.clear()
  t0 = time.perf_counter()
  runner.learn(num_learning_iterations=cfg.iterations)
  _sync(cfg.device)
  wall = time.perf_counter() - t0
  steps = cfg.iterations * agent_cfg.num_steps_per_env * nworld
  collect, learn = sum(t[0] for t in times), sum(t[1] for t in times)
  mjm = env.sim.mj_model
  row = {
    "nworld": nworld,
    "training": steps / wall,
    "update_share": learn / (collect + learn),
    "build_s": build_s,
    "warmup_s": warmup_s,
    "iterations": cfg.iterations,
    "num_steps_per_env": agent_cfg.num_steps_per_env,
    "sim": {
      "timestep": float(mjm.opt.timestep),
      "decimation": int(env_cfg.decimation),
      "iterations": int(mjm.opt.iterations),
      "ls_iterations": int(mjm.opt.ls_iterations),
      "nconmax": env_cfg.sim.nconmax,
      "njmax": env_cfg.sim.njmax,
      "ngeom": int(mjm.ngeom),
      "nu": int(mjm.nu),
    },
    "ppo": {
      "num_learning_epochs": agent_cfg.algorithm.num_learning_epochs,
      "num_mini_batches": agent_cfg.algorithm.num_mini_batches,
      "actor_hidden": list(agent_cfg.actor.hidden_dims),
    },
    "obs": {k: list(v.shape[1:]) for k, v in env.observation_manager.compute().items()},
  }
  env.close()
  return row


def main(cfg: Peer) -> dict:
  sys.meta_path.append(_Placeholder())
  import mjlab.tasks  # noqa: F401  (registers the tasks)
  import mujoco
  import torch
  import warp
  from mjlab.utils.torch import configure_torch_backends

  configure_torch_backends()  # as mjlab's train script does (TF32)
  rows = []
  for n in cfg.nworld:
    rows.append(measure(cfg, n))
    print(
      f"mjlab {cfg.task} nworld {n}: {rows[-1]['training']:.0f} env-steps/s, update share {rows[-1]['update_share']:.2f}",
      flush=True,
    )
    if torch.cuda.is_available():
      torch.cuda.empty_cache()
  payload = {
    "peer": "mjlab",
    "task": cfg.task,
    "device": torch.cuda.get_device_name(0) if cfg.device.startswith("cuda") else "cpu",
    "date": time.strftime("%Y-%m-%dT%H:%M:%S"),
    "versions": {
      "mjlab": importlib.metadata.version("mjlab"),
      "rsl_rl": importlib.metadata.version("rsl-rl-lib"),
      "mujoco": mujoco.__version__,
      "mujoco_warp": importlib.metadata.version("mujoco-warp"),
      "warp": warp.__version__,
      "torch": torch.__version__,
    },
    "placeholders": [m for m in OPTIONAL if importlib.util.find_spec(m).loader.__class__ is _Placeholder],
    "results": rows,
  }
  out = pathlib.Path(cfg.out)
  out.parent.mkdir(parents=True, exist_ok=True)
  out.write_text(json.dumps(payload, indent=2))
  print(f"wrote {out}")
  return payload


if __name__ == "__main__":
  import tyro

  main(tyro.cli(Peer))
