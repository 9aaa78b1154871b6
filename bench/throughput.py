"""`catwarp bench throughput` (or python bench/throughput.py, the same options): where the time goes,
stage by stage, against the physics limit.

For each nworld, in one process on one device:
  physics   decimation x mujoco_warp.step alone, graph-captured        -> env-steps/s
            (on standing robots, and replayed on the states N(0, 1) actions lead to)
  env       our whole captured env step (physics + every kernel)      -> env-steps/s
  rollout   env step + policy inference + storage (Runner.collect)    -> env-steps/s
  training  one PPO iteration (rollout + update)                      -> env-steps/s, update share
plus the ms of our kernels alone (the env step's graph without its physics), compile/first-step
time, peak device memory per stage, contact-buffer use and the geom pairs sent to the narrowphase,
and (on CUDA) the GPU time of every kernel of one env step, ours against MuJoCo-Warp's.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import pathlib
import re
import sys
import time

import mujoco_warp as mjw
import torch
import warp as wp

from catwarp.config import AccelConfig, Broadphase, CaTConfig, EnvConfig, PPOConfig, RunConfig, writable_file
from catwarp.env import Env
from catwarp.records import environment_facts, write_json

STAGES = ("physics", "env", "rollout", "training")


@dataclasses.dataclass
class Throughput:
  """Measure env-steps/s of each stage for a list of world counts and write JSON and a PNG."""

  task: str = "g1-flat"
  """Task to measure."""
  task_options: str = ""
  """Options of the task's own sections as `catwarp train TASK` takes them, in one quoted string
  (e.g. "--terrain.resolution 0.05", or "--robot.iterations 7": the robot is the task's, g1-rough's
  with its 8 Newton iterations and no arm colliders)."""
  nworld: tuple[int, ...] = (1024, 4096, 8192, 16384)
  """World counts to measure."""
  broadphase: Broadphase = "auto"
  """MuJoCo-Warp's broadphase (catwarp train's --env.broadphase)."""
  nconmax: int | None = None
  """Contacts per world in MuJoCo-Warp's pool (catwarp train's --env.nconmax); None: the task's."""
  njmax: int | None = None
  """Constraint rows per world (catwarp train's --env.njmax); None: the task's. Many of MuJoCo-Warp's
  solver kernels run a thread for every row of every world, used or not."""
  steps: int = 200
  """Policy steps timed for the physics and env stages."""
  iterations: int = 5
  """PPO iterations timed for the rollout and training stages (after one warm-up)."""
  device: str | None = None
  """Device; None picks CUDA when present."""
  out: str | None = None
  """JSON path; None writes runs/bench/throughput_<device>.json. A PNG is written beside it."""
  ppo: PPOConfig = dataclasses.field(default_factory=PPOConfig)
  """PPO settings of the rollout and training stages."""
  accel: AccelConfig = dataclasses.field(default_factory=AccelConfig)
  """How the rollout and the update run (CUDA graphs on by default; the baseline turns them off)."""
  baseline: bool = True
  """Also time rollout and training without CUDA graphs (the eager baseline, same env, same run)."""
  gpus: tuple[int, ...] = ()
  """Also time data-parallel training on each of these GPU counts (one process per GPU, 1 is always
  added as the reference); scaling efficiency = rate(G) / (G x rate(1))."""
  scaling_nworld: int = 4096
  """Worlds per GPU in the scaling runs."""
  kernel_steps: int = 20
  """Env steps run eagerly under Warp's CUDA activity timing for the per-kernel profile (0 skips it;
  CUDA only)."""
  checkpoint: str | None = None
  """A trained policy of the task (model.pt or its run folder): the physics limit is then also timed
  on the states it visits while walking under commands sampled as in training (physics_walking),
  the limit that training spends most of its time at."""
  walking_warmup_steps: int = 100
  """Policy steps the checkpoint's policy walks from fresh resets before its states are recorded."""

  def validate(self) -> None:
    if not self.nworld or min(self.nworld) < 1:
      raise ValueError(f"bench: --nworld needs values >= 1, got {self.nworld}")
    if (self.gpus and min(self.gpus) < 1) or self.scaling_nworld < 1:
      raise ValueError(f"bench: --gpus and --scaling-nworld need values >= 1, got {self.gpus}, {self.scaling_nworld}")
    if self.steps < 1 or self.iterations < 1:
      raise ValueError("bench: --steps and --iterations must be >= 1")
    if self.kernel_steps < 0 or self.walking_warmup_steps < 0:
      raise ValueError("bench: --kernel-steps and --walking-warmup-steps must be >= 0")
    for name in ("nconmax", "njmax"):
      v = getattr(self, name)
      if v is not None and v < 1:
        raise ValueError(f"bench: --{name} must be >= 1, got {v}")
    if self.checkpoint is not None and not pathlib.Path(self.checkpoint).exists():
      raise ValueError(f"bench: --checkpoint {self.checkpoint} does not exist")
    task_config(self)  # names a bad --task-options before any world is built


def task_config(cfg: Throughput):
  """The task's config with --task-options applied (catwarp.evaluate.with_task_options), checked
  as catwarp train checks it: a ValueError names --task-options or the option refused."""
  from catwarp.evaluate import with_task_options
  from catwarp.tasks import task_entry

  entry = task_entry(cfg.task)
  config = with_task_options(entry.config(), cfg.task_options)
  entry.validate(config)
  return config


def robot_options(cfg: Throughput) -> dict | None:
  """The robot section the bench builds the task with (None for a task without one)."""
  robot = getattr(task_config(cfg), "robot", None)
  return dataclasses.asdict(robot) if robot is not None else None


class _Memory:
  """Device memory of a stage: Warp's pool in use after it (the env's resident buffers; the captured
  step allocates nothing) and torch's allocator peak during it. Warp's own high-water mark is
  process-wide and cannot be reset, so it would not separate stages or world counts."""

  def __init__(self, device: str):
    self.cuda = device.startswith("cuda")
    self.device = device

  def reset(self) -> None:
    if self.cuda:
      torch.cuda.reset_peak_memory_stats()

  def read(self) -> dict | None:
    if not self.cuda:
      return None
    warp_now = wp.get_mempool_used_mem_current(self.device) if wp.is_mempool_enabled(self.device) else 0
    return {"warp_pool_bytes": int(warp_now), "torch_peak_bytes": int(torch.cuda.max_memory_allocated())}


def _sync(device: str) -> None:
  wp.synchronize_device(device)
  if device.startswith("cuda"):
    torch.cuda.synchronize()


def _physics_graph(env: Env):
  """decimation x mjw.step on the env's Model/Data (the env's own kernels left out)."""

  def physics():
    for _ in range(env.cfg.decimation):
      mjw.step(env.m, env.d)

  return env.capture_graph(physics)


def _kernels_graph(env: Env):
  """The env step with its physics left out: every one of our kernels and copies."""
  return env.capture_graph(lambda: env.step_launches(physics=False))


def _time_steps(env: Env, launch, steps: int, chunk: int = 50) -> float:
  """Seconds for `steps` policy steps of `launch`, from fresh resets every `chunk` steps (untimed)."""
  total, done = 0.0, 0
  while done < steps:
    n = min(chunk, steps - done)
    env.reset()
    _sync(env.device)
    t0 = time.perf_counter()
    for _ in range(n):
      launch()
    _sync(env.device)
    total += time.perf_counter() - t0
    done += n
  return total


# Data fields that carry one physics step's state into the next (what the replay restores).
_STATE_FIELDS = ("qpos", "qvel", "act", "ctrl", "qacc_warmstart")


def _state_views(env: Env) -> dict[str, torch.Tensor]:
  """Zero-copy (nworld, ...) views of the Data fields in _STATE_FIELDS (empty ones left out)."""
  return {f: wp.to_torch(getattr(env.d, f)) for f in _STATE_FIELDS if getattr(env.d, f).size}


def random_actions(actions: torch.Tensor, seed: int = 0):
  """A callable that fills `actions` with N(0, 1) draws of its own seeded generator: the random-action
  stages repeat from run to run (torch's global generator would make them differ, and with a few
  worlds the state they end in, all feet in the air say, with them)."""
  gen = torch.Generator(device=actions.device)
  gen.manual_seed(seed)
  return lambda: actions.normal_(generator=gen)


def record_states(env: Env, steps: int, act=None, warmup: int = 0) -> list[dict[str, torch.Tensor]]:
  """From fresh resets (and `warmup` unrecorded steps), `steps` env steps under the actions act(obs)
  gives (N(0, 1) actions when act is None); for each, the state that enters its physics (qpos, qvel,
  act, qacc_warmstart as the last step's resets left them, and the ctrl this step's actions give)
  and `done` (nworld,) after it (1 where the world was reset)."""
  views = _state_views(env)
  actions, obs = env.view("actions"), env.view("obs")
  policy = random_actions(actions) if act is None else (lambda: actions.copy_(act(obs)))
  env.reset()
  for _ in range(warmup):
    policy()
    env.step()
  states = []
  for _ in range(steps):
    state = {f: v.clone() for f, v in views.items() if f != "ctrl"}
    policy()
    env.step()
    state["ctrl"] = views["ctrl"].clone()  # what actions_to_ctrl wrote before the substeps
    state["done"] = env.view("done").clone()
    states.append(state)
  return states


def time_replay(env: Env, graph, states: list[dict[str, torch.Tensor]]) -> float:
  """Seconds of the physics graph alone, launched once on each recorded state: the state is written
  back into Data untimed, and only the graph is timed (CUDA events on the env's stream; a host clock
  on the CPU device, whose launches run synchronously)."""
  views = _state_views(env)
  stream = wp.stream_to_torch(env.stream) if env.stream is not None else None
  total, events = 0.0, []
  with env.scoped():
    for state in states:
      for f, v in views.items():
        v.copy_(state[f])
      if stream is not None:
        start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
        start.record(stream)
        wp.capture_launch(graph)
        end.record(stream)
        events.append((start, end))
      else:
        t0 = time.perf_counter()
        wp.capture_launch(graph)
        total += time.perf_counter() - t0
  _sync(env.device)
  return total + sum(s.elapsed_time(e) for s, e in events) / 1e3


def _replay_physics(env: Env, graph, steps: int, chunk: int = 50, act=None, warmup: int = 0) -> float:
  """Seconds of the physics graph alone on the states the env visits under N(0, 1) actions (or a
  policy's act(obs), after `warmup` steps from each reset), recorded and replayed `chunk` steps at a
  time. Standing robots, which the `physics` stage steps, load the solver differently from the
  flailing and falling ones an untrained policy drives, which the rollout and training stages
  step, and from the walking ones of a trained policy, which most of training steps."""
  total, done = 0.0, 0
  while done < steps:
    n = min(chunk, steps - done)
    total += time_replay(env, graph, record_states(env, n, act, warmup))
    done += n
  return total


def _walking_policy(cfg: Throughput, env: Env):
  """act(obs) of the checkpoint's deterministic policy, for the env of the bench's task."""
  from catwarp.checkpoints import load_checkpoint
  from catwarp.evaluate import policy_from_checkpoint

  policy = policy_from_checkpoint(load_checkpoint(cfg.checkpoint, env.torch_device), env, cfg.checkpoint)
  return torch.no_grad()(policy.mu)


_HASH = re.compile(r"_[0-9a-f]{8}$")  # Kernel.get_mangled_name: key + "_" + 8 hex digits


def _catwarp_kernel_names() -> set[str]:
  """Names of every Warp kernel defined in catwarp.kernels.* (the env step's own kernels)."""
  prefix = "catwarp.kernels."
  return {
    obj.key
    for name, mod in list(sys.modules.items())
    if name.startswith(prefix)
    for obj in vars(mod).values()
    if isinstance(obj, wp.Kernel)
  }


def split_kernel_times(results, ours: set[str], steps: int) -> dict:
  """Warp timing results (objects with `name`, `filter`, `elapsed` in ms) of `steps` env steps ->
  GPU ms per env step by group (catwarp's kernels, MuJoCo-Warp's, and copies and fills, Warp's
  builtin kernels among them) and per kernel (launches and ms per step), the costliest first."""
  per: dict[str, list] = {}
  groups = {"catwarp": 0.0, "mujoco_warp": 0.0, "copies": 0.0}
  for r in results:
    if r.filter in (wp.TIMING_MEMCPY, wp.TIMING_MEMSET):
      name, group = ("memcpy" if r.filter == wp.TIMING_MEMCPY else "memset"), "copies"
    elif r.filter == wp.TIMING_KERNEL_BUILTIN:  # Warp's own fill/copy kernels, whoever asked for them
      name, group = r.name, "copies"
    else:
      name = _HASH.sub("", r.name.removeprefix("forward kernel "))
      group = "catwarp" if name in ours else "mujoco_warp"
    entry = per.setdefault(name, [group, 0, 0.0])
    entry[1] += 1
    entry[2] += r.elapsed
    groups[group] += r.elapsed / steps
  kernels = [
    {"name": k, "group": g, "launches_per_step": n / steps, "ms_per_step": ms / steps}
    for k, (g, n, ms) in sorted(per.items(), key=lambda kv: -kv[1][2])
  ]
  return {"steps": steps, "ms_per_step": groups, "kernels": kernels}


def _kernel_profile(env: Env, steps: int) -> dict | None:
  """GPU time of each kernel of `steps` env steps, launched eagerly (the captured step runs the same
  kernels; inside a graph they are not timed one by one). None on the CPU or with steps = 0."""
  if steps == 0 or not env.device.startswith("cuda"):
    return None
  env.reset()
  with env.scoped():
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL | wp.TIMING_KERNEL_BUILTIN | wp.TIMING_MEMCPY | wp.TIMING_MEMSET)
    for _ in range(steps):
      env.step_launches()
    results = wp.timing_end()
  return split_kernel_times(results, _catwarp_kernel_names(), steps)


def _fit_minibatch(ppo: PPOConfig, nworld: int) -> PPOConfig:
  """Minibatches no larger than one rollout of `nworld` worlds."""
  return dataclasses.replace(ppo, minibatch_size=min(ppo.minibatch_size, ppo.horizon * nworld))


@torch.no_grad()
def _time_rollout_parts(runner, iterations: int) -> dict:
  """Seconds per rollout spent in the policy's half-steps (normalise, sample, store) and in the
  storage half-steps plus the final critic pass, each replayed alone, as the runner runs them (graphs
  or eager). The rest of a rollout is the env stepping under the policy's actions."""
  horizon = runner.ppo_cfg.horizon
  act, record, final = runner.collector.half_steps()
  device = runner.env.device
  out = {}
  for name, half, last in (("policy", act, None), ("storage", record, final)):
    _sync(device)
    t0 = time.perf_counter()
    for _ in range(iterations):
      for t in range(horizon):
        half(t)
      if last is not None:
        last()
    _sync(device)
    out[name] = (time.perf_counter() - t0) / iterations
  return out


def _time_ppo(env: Env, ppo: PPOConfig, accel: AccelConfig, iterations: int, mem: _Memory, memory: dict) -> dict:
  """Rollout and training stages with a fresh runner: env-steps/s and the update's share."""
  from catwarp.runner import Runner

  runner = Runner(env, ppo, RunConfig(console=False, log_dir="/tmp/catwarp-bench"), accel=accel)
  steps = iterations * ppo.horizon * env.nworld
  env.reset()
  for _ in range(2):  # warm-up: the first collect and update run eagerly, the second capture graphs
    runner.ppo.update(runner.rollout, runner.collect(), 0.0)
  mem.reset()
  _sync(env.device)
  t0 = time.perf_counter()
  for _ in range(iterations):
    runner.collect()
  _sync(env.device)
  rollout_s = (time.perf_counter() - t0) / iterations  # one rollout
  out = {"rollout": steps / iterations / rollout_s}
  memory["rollout"] = mem.read()
  parts = _time_rollout_parts(runner, iterations)
  out["rollout_split_s"] = {**parts, "env": rollout_s - parts["policy"] - parts["storage"]}
  mem.reset()
  t_collect = t_update = 0.0
  for _ in range(iterations):
    _sync(env.device)
    t0 = time.perf_counter()
    last = runner.collect()
    _sync(env.device)
    t1 = time.perf_counter()
    runner.ppo.update(runner.rollout, last, 0.0)
    _sync(env.device)
    t_collect += t1 - t0
    t_update += time.perf_counter() - t1
  out["training"] = steps / (t_collect + t_update)
  out["update_share"] = t_update / (t_collect + t_update)
  out["update_s"] = t_update / iterations
  out["cuda_graphs"] = runner.captured
  memory["training"] = mem.read()
  del runner
  gc.collect()
  return out


def measure(cfg: Throughput, nworld: int) -> dict:
  """One row of the table: every stage at `nworld` worlds."""
  from catwarp.tasks import make_task

  mem = _Memory(cfg.device or ("cuda:0" if wp.is_cuda_available() else "cpu"))
  t0 = time.perf_counter()
  env = Env(
    make_task(cfg.task, task_config(cfg)),
    EnvConfig(nworld=nworld, device=cfg.device, broadphase=cfg.broadphase, nconmax=cfg.nconmax, njmax=cfg.njmax),
    CaTConfig(),
  )
  compile_s = time.perf_counter() - t0
  zeros = torch.zeros((nworld, env.task.num_actions), device=env.torch_device)
  t0 = time.perf_counter()
  env.step(zeros)
  _sync(env.device)
  first_step_s = time.perf_counter() - t0
  row: dict = {"nworld": nworld, "compile_s": compile_s, "first_step_s": first_step_s, "memory_bytes": {}}

  graph = _physics_graph(env)
  env.view("actions").zero_()
  mem.reset()
  secs = _time_steps(env, lambda: env.replay_graph(graph), cfg.steps)
  row["physics"] = cfg.steps * nworld / secs
  row["memory_bytes"]["physics"] = mem.read()

  kernels = _kernels_graph(env)  # our kernels' own share of the env step, gaps between them included
  row["kernels_ms_per_step"] = 1e3 * _time_steps(env, lambda: env.replay_graph(kernels), cfg.steps) / cfg.steps

  mem.reset()
  secs = _time_steps(env, lambda: env.step(zeros), cfg.steps)
  row["env"] = cfg.steps * nworld / secs
  row["memory_bytes"]["env"] = mem.read()
  used, size = env.contact_usage()
  row["contacts"] = {"used": used, "pool": size, "share": used / max(size, 1), "pairs": env.narrowphase_pairs()}
  row["contacts"]["rows"], row["contacts"]["rows_max_world"] = env.d.njmax, int(env.d.nefc.numpy().max())

  # The env step again under N(0, 1) actions, as an untrained policy sends: robots that flail and
  # fall make more contacts and resets than standing ones. Set beside `rollout`, it tells the
  # policy's own cost from that of the physics it causes.
  draw = random_actions(env.view("actions"))
  secs = _time_steps(env, lambda: (draw(), env.step()), cfg.steps)
  row["env_random_actions"] = cfg.steps * nworld / secs
  used, _ = env.contact_usage()
  row["contacts"]["used_random_actions"] = used
  row["contacts"]["pairs_random_actions"] = env.narrowphase_pairs()
  row["contacts"]["rows_max_world_random_actions"] = int(env.d.nefc.numpy().max())
  row["physics_random_actions"] = cfg.steps * nworld / _replay_physics(env, graph, cfg.steps)
  if cfg.checkpoint is not None:
    walk = _walking_policy(cfg, env)
    env.set_progress(1.0)  # the trained policy's constraints
    secs = _replay_physics(env, graph, cfg.steps, act=walk, warmup=cfg.walking_warmup_steps)
    row["physics_walking"] = cfg.steps * nworld / secs
    env.set_progress(0.0)
  env.view("actions").zero_()  # the profile steps standing robots, as the env stage does
  row["kernel_profile"] = _kernel_profile(env, cfg.kernel_steps)

  ppo = _fit_minibatch(cfg.ppo, nworld)
  row.update(_time_ppo(env, ppo, cfg.accel, cfg.iterations, mem, row["memory_bytes"]))
  if cfg.baseline and cfg.accel.cuda_graphs:
    # the same stages without CUDA graphs for the policy and the update, measured on the same env
    eager = dataclasses.replace(cfg.accel, cuda_graph_update=False, cuda_graph_rollout=False)
    row["baseline_no_cuda_graphs"] = _time_ppo(env, ppo, eager, cfg.iterations, mem, {})
  for stage in STAGES[1:]:
    row[f"{stage}_vs_physics"] = row[stage] / row["physics"]
  # the stages that step flailing robots, over the physics limit on the states they visit
  for stage in ("env_random_actions", "rollout", "training"):
    row[f"{stage}_vs_physics_random"] = row[stage] / row["physics_random_actions"]
    if "physics_walking" in row:
      row[f"{stage}_vs_physics_walking"] = row[stage] / row["physics_walking"]
  return row


def _scaling_rank(dist, cfg: Throughput, out: str) -> None:
  """One rank of a data-parallel training measurement; rank 0 writes the global rate to `out`."""
  from catwarp.distributed import device_for
  from catwarp.runner import Runner
  from catwarp.tasks import make_task

  device = device_for(dist, cfg.device)
  env = Env(
    make_task(cfg.task, task_config(cfg)),
    EnvConfig(
      nworld=cfg.scaling_nworld,
      device=device,
      seed=dist.rank,
      broadphase=cfg.broadphase,
      nconmax=cfg.nconmax,
      njmax=cfg.njmax,
    ),
  )
  ppo = _fit_minibatch(cfg.ppo, cfg.scaling_nworld)
  runner = Runner(env, ppo, RunConfig(console=False, log_dir="/tmp/catwarp-bench"), dist=dist, accel=cfg.accel)
  for _ in range(2):
    runner.ppo.update(runner.rollout, runner.collect(), 0.0)
  _sync(env.device)
  dist.barrier()
  t0 = time.perf_counter()
  for _ in range(cfg.iterations):
    runner.ppo.update(runner.rollout, runner.collect(), 0.0)
  _sync(env.device)
  dist.barrier()
  secs = time.perf_counter() - t0
  if dist.is_main:
    rate = cfg.iterations * runner.global_batch / secs
    pathlib.Path(out).write_text(json.dumps({"gpus": dist.world_size, "training": rate, "seconds": secs}))


def measure_scaling(cfg: Throughput) -> list[dict]:
  """Data-parallel training env-steps/s (all ranks together) per GPU count, and scaling efficiency."""
  import tempfile

  from catwarp import distributed

  rows = []
  for g in sorted({1, *cfg.gpus}):
    out = pathlib.Path(tempfile.mkdtemp(prefix="catwarp-scaling-")) / "rate.json"
    distributed.spawn(_scaling_rank, g, cfg.device, cfg, str(out))
    rows.append({**json.loads(out.read_text()), "nworld_per_gpu": cfg.scaling_nworld})
  for r in rows:
    r["efficiency"] = r["training"] / (r["gpus"] * rows[0]["training"])
  return rows


def plot(rows: list[dict], path: pathlib.Path, title: str) -> None:
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  rows = sorted(rows, key=lambda r: r["nworld"])  # measured in the order asked, drawn left to right
  fig, ax = plt.subplots(figsize=(6, 4))
  n = [r["nworld"] for r in rows]
  for stage in STAGES:
    ax.plot(n, [r[stage] for r in rows], marker="o", label=stage)
  ax.plot(
    n, [r["physics_random_actions"] for r in rows], marker=".", ls=":", color="C0", label="physics, N(0, 1) actions"
  )
  if all("physics_walking" in r for r in rows):
    ax.plot(n, [r["physics_walking"] for r in rows], marker=".", ls="--", color="C0", label="physics, walking policy")
  base = [r.get("baseline_no_cuda_graphs") for r in rows]
  if all(base):
    ax.plot(n, [b["training"] for b in base], marker="x", ls="--", color="grey", label="training, no CUDA graphs")
  ax.set_xscale("log", base=2)
  ax.set_yscale("log")
  ax.set_xlabel("nworld")
  ax.set_ylabel("env-steps/s")
  ax.set_title(title, fontsize=9)
  ax.grid(alpha=0.3, which="both")
  ax.legend()
  fig.tight_layout()
  fig.savefig(path, dpi=110)


def table(rows: list[dict]) -> str:
  cols = (
    "nworld", "physics", "env", "phys rand", "env rand", "rollout", "training", "env/phys", "train/phys",
    "train/phys rand", "update", "kernels ms/step", "pol/sto/upd ms", "no-graph train", "contacts",
  )  # fmt: skip
  widths = (7, 11, 11, 11, 11, 11, 11, 8, 10, 15, 7, 15, 16, 14, 9)
  lines = [" ".join(f"{c:>{w}}" for c, w in zip(cols, widths))]
  for r in rows:
    base = r.get("baseline_no_cuda_graphs")
    cells = (
      r["nworld"], f"{r['physics']:.0f}", f"{r['env']:.0f}", f"{r['physics_random_actions']:.0f}", f"{r['env_random_actions']:.0f}",
      f"{r['rollout']:.0f}", f"{r['training']:.0f}", f"{r['env_vs_physics']:.2f}", f"{r['training_vs_physics']:.2f}",
      f"{r['training_vs_physics_random']:.2f}", f"{r['update_share']:.2f}",
      f"{r['kernels_ms_per_step']:.3f}",
      "/".join(f"{1e3 * x:.1f}" for x in (r["rollout_split_s"]["policy"], r["rollout_split_s"]["storage"], r["update_s"])),
      f"{base['training']:.0f}" if base else "-", f"{r['contacts']['share']:.3f}",
    )  # fmt: skip
    lines.append(" ".join(f"{c:>{w}}" for c, w in zip(cells, widths)))
  return "\n".join(lines)


def kernel_summary(profile: dict, top: int = 8) -> str:
  """Two lines: GPU ms per env step by group, then the costliest catwarp kernels."""
  g = profile["ms_per_step"]
  ours = [k for k in profile["kernels"] if k["group"] == "catwarp"][:top]
  return (
    f"  GPU ms per env step ({profile['steps']} eager steps): catwarp {g['catwarp']:.3f}, "
    f"mujoco_warp {g['mujoco_warp']:.3f}, copies {g['copies']:.3f}\n  catwarp's costliest: "
    + ", ".join(f"{k['name']} {k['ms_per_step']:.3f}" for k in ours)
  )


def run_throughput(cfg: Throughput) -> dict:
  """Measure every nworld in turn; the JSON and PNG are rewritten after each row, so that a run cut
  short (a lost GPU lease, a crash at a larger nworld) keeps what it measured ("complete": false)."""
  cfg.validate()
  cfg.ppo.validate()
  cfg.accel.validate()
  facts = environment_facts()
  device_tag = facts["device"].replace(" ", "_").lower()
  out = pathlib.Path(cfg.out) if cfg.out else pathlib.Path("runs/bench") / f"throughput_{device_tag}.json"
  writable_file(out, "--out")
  payload = {
    **facts,
    "task": cfg.task,
    "task_options": cfg.task_options,
    "broadphase": cfg.broadphase,
    "nconmax": cfg.nconmax,  # None: the task's (the rows' contacts.pool / nworld and njmax say what was used)
    "njmax": cfg.njmax,
    "decimation": EnvConfig().decimation,
    "steps": cfg.steps,
    "iterations": cfg.iterations,
    "ppo": dataclasses.asdict(cfg.ppo),
    "accel": dataclasses.asdict(cfg.accel),
    "robot": robot_options(cfg),
    "checkpoint": cfg.checkpoint,
    "units": "env-steps/s (one env-step = one policy step of one world)",
    "results": [],
    "scaling": None,
    "complete": False,
  }
  rows = payload["results"]
  for n in cfg.nworld:
    rows.append(measure(cfg, n))
    gc.collect()  # free the last env's device buffers before the next, larger one
    print(table(rows[-1:]), flush=True)
    if rows[-1]["kernel_profile"]:
      print(kernel_summary(rows[-1]["kernel_profile"]), flush=True)
    _write(payload, out, f"{cfg.task} on {facts['device']}")
  payload["scaling"] = measure_scaling(cfg) if cfg.gpus else None
  payload["complete"] = True
  _write(payload, out, f"{cfg.task} on {facts['device']}")
  print(table(rows))
  for r in rows:
    if "physics_walking" in r:
      print(
        f"nworld {r['nworld']}: physics on a walking policy's states {r['physics_walking']:.0f} env-steps/s; "
        f"training / that limit {r['training_vs_physics_walking']:.2f}"
      )
  for r in payload["scaling"] or []:
    print(
      f"{r['gpus']} GPU(s) x {r['nworld_per_gpu']} worlds: {r['training']:.0f} training env-steps/s, efficiency {r['efficiency']:.2f}"
    )
  print(f"wrote {out} and {out.with_suffix('.png')}")
  return payload


def _write(payload: dict, out: pathlib.Path, title: str) -> None:
  """The JSON and the PNG of the rows so far."""
  write_json(out, payload)
  plot(payload["results"], out.with_suffix(".png"), title)


if __name__ == "__main__":
  from catwarp.cli import main

  sys.exit(main(["bench", "throughput", *sys.argv[1:]]))
