"""Training loop: rollouts from the env's zero-copy views, CaT-PPO updates, logs and checkpoints."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
import signal
import sys
import threading
import time

import numpy as np
import torch

from catwarp.config import AccelConfig, PPOConfig, RunConfig, writable_file
from catwarp.distributed import SINGLE, Dist
from catwarp.env import Env
from catwarp.kernels.mdp import Stat
from catwarp.modules import ActorCritic
from catwarp.ppo import PPO, Rollout

CHECKPOINT_VERSION = 3
"""3: the config has an accel section (2 and 1 kept its switches in ppo: config.accel_fields maps
them); 2: the config holds the task's own sections only (1 held every task's)."""
READS_VERSIONS = (1, 2, 3)
STATE_FILE = "state.pt"
CHECKPOINT_KEYS = (
  "task",
  "num_obs",
  "num_critic_obs",
  "num_actions",
  "iteration",
  "policy",
  "optimizer",
  "lr",
  "c_max",
  "config",
)
WARMUP_ITERATIONS = 2
"""The first iterations of a process compile (Warp modules, torch.compile) and capture the CUDA
graphs: about 20 s on an H100, 1-2 s once compiled. They count as iterations but not as training
time, so that a wall-time budget (run.max_time_s) buys the same training however warm the caches
are; their time is kept apart as warmup_s."""


class CheckpointError(ValueError):
  pass


class Interrupted(Exception):
  """Training stopped by SIGINT or SIGTERM once its current iteration had finished; the checkpoint of
  that iteration is written. `exit_code` is the shell's 128 + signal number."""

  def __init__(self, signum: int, iteration: int, path: pathlib.Path):
    self.exit_code = 128 + signum
    name = signal.Signals(signum).name
    super().__init__(
      f"stopped by {name} after iteration {iteration}; checkpoint written to {path} (resume with --run.resume {path.parent})"
    )


class _StopOnSignals:
  """While active (in the main thread), the first SIGINT or SIGTERM only asks the training loop to
  stop after its current iteration; a second one aborts at once (KeyboardInterrupt)."""

  SIGNALS = (signal.SIGINT, signal.SIGTERM)

  def __init__(self, announce: bool):
    self.signum, self.announce, self._old = 0, announce, {}

  def _handle(self, signum, frame):
    if self.signum:
      raise KeyboardInterrupt
    self.signum = signum
    if self.announce:
      print(
        f"catwarp: {signal.Signals(signum).name}: stopping after this iteration (again to abort)",
        file=sys.stderr,
        flush=True,
      )

  def __enter__(self):
    if threading.current_thread() is threading.main_thread():
      self._old = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
      for s in self.SIGNALS:  # restart interrupted system calls: gloo's and NCCL's waits do not expect EINTR
        signal.siginterrupt(s, False)
    return self

  def __exit__(self, *exc):
    for s, h in self._old.items():
      signal.signal(s, h)


def make_policy(env: Env, cfg: PPOConfig) -> ActorCritic:
  t = env.task
  return ActorCritic(
    t.num_obs, t.num_critic_obs, t.num_actions, cfg.actor_hidden, cfg.critic_hidden, cfg.init_std, cfg.normalize_obs
  ).to(env.torch_device)


def save_checkpoint(path: pathlib.Path, payload: dict) -> None:
  """Write atomically: a temporary file in the same folder, then rename over the target. On failure
  (a full disk, say) the target is untouched, the partial temporary file removed, and OSError raised."""
  path.parent.mkdir(parents=True, exist_ok=True)
  tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
  try:
    torch.save(payload, tmp)
    os.replace(tmp, path)
  except BaseException:
    tmp.unlink(missing_ok=True)
    raise


class CheckpointWriteError(OSError):
  """The last checkpoint of a run could not be written; the one before it is kept."""


def load_checkpoint(path: str | os.PathLike, device="cpu") -> dict:
  p = pathlib.Path(path)
  if p.is_dir():
    p = p / "model.pt"
  if not p.is_file():
    raise CheckpointError(f"checkpoint {p} does not exist")
  try:
    payload = torch.load(p, map_location=device, weights_only=False)
  except Exception as e:  # noqa: BLE001 - any unreadable file is the same user error
    raise CheckpointError(f"checkpoint {p} cannot be read: {e}") from e
  if not isinstance(payload, dict) or "version" not in payload:
    raise CheckpointError(f"{p} is not a catwarp checkpoint")
  if payload["version"] not in READS_VERSIONS:
    known = ", ".join(map(str, READS_VERSIONS))
    raise CheckpointError(f"checkpoint {p} is of version {payload['version']!r}; this catwarp reads versions {known}")
  missing = [k for k in CHECKPOINT_KEYS if k not in payload]
  if missing:
    raise CheckpointError(f"checkpoint {p} lacks {', '.join(missing)}")
  return payload


def check_fits(payload: dict, env: Env, source: str) -> None:
  t = env.task
  want = {"task": t.name, "num_obs": t.num_obs, "num_critic_obs": t.num_critic_obs, "num_actions": t.num_actions}
  got = {k: payload.get(k) for k in want}
  if got != want:
    raise CheckpointError(f"checkpoint {source} does not fit task {t.name}: it has {got}, the task needs {want}")


def holds_run(folder: pathlib.Path) -> bool:
  """Whether a training already wrote into `folder` (its config or a checkpoint)."""
  return (folder / "config.json").exists() or (folder / "model.pt").exists()


def run_dir(run_cfg: RunConfig, task_name: str) -> pathlib.Path:
  """The folder a training writes to: the resumed run's (a run folder, or the folder of a .pt file,
  unless run_name names another), else log_dir/run_name, else log_dir/<task>-<time> with a suffix
  (-2, -3, ...) that the folders already there do not have."""
  if run_cfg.resume:
    src = pathlib.Path(run_cfg.resume)
    if src.is_dir():
      return src
    if run_cfg.run_name is None:
      return src.parent
  if run_cfg.run_name is not None:
    return pathlib.Path(run_cfg.log_dir) / run_cfg.run_name
  base = pathlib.Path(run_cfg.log_dir) / f"{task_name}-{time.strftime('%Y%m%d-%H%M%S')}"
  folder, k = base, 1
  while folder.exists():
    k += 1
    folder = base.with_name(f"{base.name}-{k}")
  return folder


class RunLock:
  """An exclusive lock on a run folder (flock on <folder>/.lock), held until close() or the process
  ends: a second training into the same folder fails at once instead of interleaving its files."""

  def __init__(self, folder: pathlib.Path):
    import fcntl

    folder.mkdir(parents=True, exist_ok=True)
    self._file = open(folder / ".lock", "a+")  # noqa: SIM115 - held for the run's lifetime
    try:
      fcntl.flock(self._file, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
      self._file.close()
      raise ValueError(
        f"another training is writing to {folder} (its .lock is held); wait for it or pick another --run.run-name"
      ) from None

  def close(self) -> None:
    self._file.close()


def claim_run_dir(run_cfg: RunConfig, task_name: str) -> tuple[pathlib.Path, RunLock]:
  """The run folder (run_dir), checked and locked before any work: a folder that holds a run is only
  written to with --run.resume or --run.overwrite."""
  folder = run_dir(run_cfg, task_name)
  writable_file(folder / "config.json", "--run.log-dir" if not run_cfg.resume else "--run.resume")
  if holds_run(folder) and not run_cfg.resume and not run_cfg.overwrite:
    raise ValueError(
      f"{folder} already holds a run: --run.resume {folder} continues it, --run.overwrite replaces it, "
      "or pick another --run.run-name"
    )
  lock = RunLock(folder)
  if run_cfg.overwrite and not run_cfg.resume:  # the old run's files go, its TensorBoard curves too
    for f in [folder / "model.pt", folder / "config.json", *folder.glob("events.out.tfevents.*")]:
      f.unlink(missing_ok=True)
  return folder, lock


class Runner:
  def __init__(
    self,
    env: Env,
    ppo_cfg: PPOConfig,
    run_cfg: RunConfig,
    config_dict: dict | None = None,
    dist: Dist = SINGLE,
    accel: AccelConfig | None = None,
  ):
    accel = accel or AccelConfig()
    for part in (ppo_cfg, run_cfg, accel):
      part.validate()
    self.env, self.ppo_cfg, self.run_cfg, self.dist, self.accel = env, ppo_cfg, run_cfg, dist, accel
    if env.torch_device.type == "cuda":  # process-wide switches: the last runner built sets them
      torch.backends.cuda.matmul.allow_tf32 = accel.tf32
      torch.backends.cudnn.allow_tf32 = accel.tf32
    self.config_dict = config_dict or {}
    torch.manual_seed(env.cfg.seed)  # the env's seed is offset by rank: sampling differs per rank,
    self.policy = make_policy(env, ppo_cfg)
    dist.broadcast_module_(self.policy)  # the initial parameters do not
    self.ppo = PPO(self.policy, ppo_cfg, env.torch_device, dist, accel)
    self.global_batch = ppo_cfg.horizon * env.nworld * dist.world_size
    self.iteration = 0
    self.elapsed_s = 0.0  # training wall time: what max_time_s and the curricula count
    self.warmup_s = 0.0  # wall time of this process's first WARMUP_ITERATIONS iterations (compilation)
    self._process_iterations = 0
    self.startup: dict[str, float] = {}  # this process's start-up in s by stage, set by the CLI
    self.history: list[dict] = []
    self.dir = run_dir(run_cfg, env.task.name)
    self._rng_to_restore: dict | None = None  # state.pt's generators, set in learn() (resume)
    self.saved_iteration = 0  # the iteration of the last checkpoint written (rank 0)
    if run_cfg.resume:
      self._resume(run_cfg.resume)
    self.writer = None
    t = env.task
    self.rollout = Rollout.empty(
      ppo_cfg.horizon, env.nworld, t.num_obs, t.num_critic_obs, t.num_actions, env.torch_device
    )
    names = ("obs", "critic_obs", "actions", "reward", "delta", "done", "timeout", "terminal_obs", "nonfinite")
    self.views = {k: env.view(k) for k in names}
    self.last_values = torch.zeros(env.nworld, device=env.torch_device)
    # The critic's normalised inputs of one rollout, (2 x horizon + 1, N, num_critic_obs): s_t for
    # t < T, then s_terminal of each step, then s_T. The critic runs once over all of them after the
    # last step (one large batch instead of 2 x horizon + 1 small ones); its weights do not change
    # within a rollout and each row was normalised with the statistics of its own step.
    self.critic_in = torch.zeros((2 * ppo_cfg.horizon + 1, env.nworld, t.num_critic_obs), device=env.torch_device)
    self.noise = torch.zeros((env.nworld, t.num_actions), device=env.torch_device)  # N(0, 1) of each policy step
    self.use_graphs = accel.cuda_graph_rollout and env.torch_device.type == "cuda"
    # The policy half-step's maths and the s_terminal normalisation; with --accel.compile (on, or auto on
    # CUDA) Inductor fuses each into a few kernels (the rollout's policy cost is kernel latency, not arithmetic).
    self._policy_step, self._norm_critic = self._policy_maths, self.policy.critic_obs_norm
    if accel.compiles(env.torch_device):
      self._policy_step = torch.compile(self._policy_maths, fullgraph=True, dynamic=False)
      self._norm_critic = torch.compile(self.policy.critic_obs_norm, fullgraph=True, dynamic=False)
    self.c_max_view = env.view("c_max")
    self.rollout_graphs = None
    self.collects = 0

  # -- checkpoints ------------------------------------------------------------------------------------

  def payload(self) -> dict:
    t = self.env.task
    return {
      "version": CHECKPOINT_VERSION,
      "task": t.name,
      "num_obs": t.num_obs,
      "num_critic_obs": t.num_critic_obs,
      "num_actions": t.num_actions,
      "iteration": self.iteration,
      "elapsed_s": self.elapsed_s,
      "warmup_s": self.warmup_s,
      "startup": self.startup,
      "policy": self.policy.state_dict(),
      "optimizer": self.ppo.optimizer.state_dict(),
      "lr": self.ppo.lr,
      "c_max": self.env.c_max.numpy(),
      "config": self.config_dict,
      "history": self.history,
    }

  def save(self, name: str = "model.pt") -> pathlib.Path:
    """model.pt (the policy, its optimiser and the run's config and history) and, beside it,
    state.pt (the worlds and the random generators, for a resume that continues exactly; single
    process only). state.pt is written first: a kill between the two leaves a state.pt of a later
    iteration than model.pt, which a resume detects."""
    path = self.dir / name
    if self.dist.is_main:
      if not self.dist.enabled:
        save_checkpoint(path.with_name(STATE_FILE), self.training_state())
      save_checkpoint(path, self.payload())
      self.saved_iteration = self.iteration
    return path

  def _save_or_warn(self, final: bool) -> pathlib.Path:
    """A periodic save that fails (a full disk) is said in one line and training goes on, its
    previous checkpoint kept; the final one raises CheckpointWriteError (one line, exit 2)."""
    try:
      return self.save()
    except OSError as e:
      kept = (
        f"the checkpoint of iteration {self.saved_iteration} is kept"
        if self.saved_iteration
        else "no checkpoint is kept"
      )
      what = f"could not write the checkpoint of iteration {self.iteration} in {self.dir} ({e.strerror or e}); {kept}"
      if final:
        raise CheckpointWriteError(what) from e
      print(f"catwarp: warning: {what}; training goes on and retries at the next save", file=sys.stderr, flush=True)
      return self.dir / "model.pt"

  def training_state(self) -> dict:
    rng = {"cpu": torch.get_rng_state()}
    if self.env.torch_device.type == "cuda":
      rng["cuda"] = torch.cuda.get_rng_state(self.env.torch_device)
    return {"version": CHECKPOINT_VERSION, "iteration": self.iteration, "env": self.env.state_dict(), "rng": rng}

  def _resume_state(self, source: str, iteration: int) -> None:
    """The worlds and generators of state.pt beside the checkpoint, when they are of its iteration;
    otherwise the worlds start from fresh resets, which is said in one line."""
    src = pathlib.Path(source)
    path = (src if src.is_dir() else src.parent) / STATE_FILE
    why = None
    if self.dist.enabled:
      why = "several ranks (each rank's worlds are not saved)"
    elif not path.is_file():
      why = f"no {STATE_FILE} beside the checkpoint"
    else:
      try:
        state = torch.load(path, map_location="cpu", weights_only=False)
      except Exception as e:  # noqa: BLE001 - a damaged state only costs exactness
        state, why = None, f"{path} cannot be read ({str(e).splitlines()[0][:80]})"
      if state is not None and state.get("iteration") != iteration:
        why = f"{path} is of iteration {state.get('iteration')}, the checkpoint of {iteration}"
      elif state is not None:
        why = self.env.load_state_dict(state["env"])
        if why is None:
          self._rng_to_restore = state["rng"]
          return
        why = f"{path} does not fit this env: {why}"
    if self.dist.is_main:  # even without the console: the run will not repeat the uninterrupted one
      print(f"catwarp: resuming with fresh worlds: {why}", file=sys.stderr, flush=True)

  def _resume(self, source: str) -> None:
    payload = load_checkpoint(source, self.env.torch_device)
    check_fits(payload, self.env, source)
    try:
      self.policy.load_state_dict(payload["policy"])
      self.ppo.load_optimizer_state(payload["optimizer"])
    except (RuntimeError, ValueError, KeyError) as e:
      raise CheckpointError(f"checkpoint {source} does not fit the network: {str(e).splitlines()[0]}") from e
    self.ppo.set_lr(payload["lr"])
    self.iteration = int(payload["iteration"])
    self.saved_iteration = self.iteration
    self.elapsed_s = float(payload.get("elapsed_s", 0.0))
    self.warmup_s = float(payload.get("warmup_s", 0.0))
    self.history = list(payload.get("history", []))
    self.env.c_max.assign(np.asarray(payload["c_max"], np.float32))
    self.env.c_max_initialized.fill_(1)
    self._resume_state(source, self.iteration)

  # -- training -----------------------------------------------------------------------------------------

  def progress(self) -> float:
    p = self.iteration / self.run_cfg.max_iterations
    if self.run_cfg.max_time_s is not None:
      p = max(p, self.elapsed_s / self.run_cfg.max_time_s)
    return min(1.0, p)

  def _policy_maths(
    self, obs: torch.Tensor, cobs: torch.Tensor, noise: torch.Tensor, update: bool
  ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """obs (N, no), critic obs (N, nc), noise (N, na) -> actions, log pi (N,), mu, normalised critic obs.
    With `update`, the normalisers take this batch first."""
    pol = self.policy
    if update:
      pol.update_normalizers(obs, cobs)
    actions, log_prob, mu = pol.act(obs, noise)
    return actions, log_prob, mu, pol.critic_obs_norm(cobs)

  def _act(self, t: int) -> None:
    """Policy half of step t: normalise, sample, store s_t, a_t, log pi, mu and the critic's input; set the env's actions."""
    v, r = self.views, self.rollout
    obs, cobs = v["obs"], v["critic_obs"]
    self.noise.normal_()  # drawn in place, outside the compiled maths: the same draws either way
    # with several ranks the normalisers reduce over them, outside any graph (collect)
    actions, log_prob, mu, cobs_n = self._policy_step(obs, cobs, self.noise, not self.dist.enabled)
    r.obs[t].copy_(obs)
    r.critic_obs[t].copy_(cobs)
    r.actions[t].copy_(actions)
    r.log_probs[t].copy_(log_prob)
    r.mu[t].copy_(mu)
    self.critic_in[t].copy_(cobs_n)
    v["actions"].copy_(actions)

  def _record(self, t: int) -> None:
    """Env half of step t: store r_t, delta_t, done, time-out and the critic's input s_terminal."""
    v, r = self.views, self.rollout
    r.rewards[t].copy_(v["reward"])
    r.delta[t].copy_(v["delta"])
    r.dones[t].copy_(v["done"])
    r.timeouts[t].copy_(v["timeout"])
    r.nonfinite[t].copy_(v["nonfinite"])
    self.critic_in[self.ppo_cfg.horizon + t].copy_(self._norm_critic(v["terminal_obs"]))

  def _critic_pass(self) -> None:
    """After the last step: V(s_t), V(s_terminal) of timed-out worlds and V(s_T), in one critic pass."""
    T, r = self.ppo_cfg.horizon, self.rollout
    self.critic_in[2 * T].copy_(self._norm_critic(self.views["critic_obs"]))
    values = self.policy.value_normalized(self.critic_in)  # (2T + 1, N)
    r.values.copy_(values[:T])
    r.terminal_values.copy_(values[T : 2 * T] * r.timeouts)
    self.last_values.copy_(values[2 * T])

  def _capture_rollout(self) -> None:
    """One CUDA graph per half-step (2 x horizon + 1, one memory pool, replayed in capture order)."""
    pool = torch.cuda.graph_pool_handle()
    acts, records = [], []
    for t in range(self.ppo_cfg.horizon):
      for fn, graphs in ((self._act, acts), (self._record, records)):
        g = torch.cuda.CUDAGraph()
        with torch.cuda.graph(g, pool=pool):
          fn(t)
        graphs.append(g)
    last = torch.cuda.CUDAGraph()
    with torch.cuda.graph(last, pool=pool):
      self._critic_pass()
    self.rollout_graphs = (acts, records, last)

  def half_steps(self):
    """The rollout's parts as collect runs them (replays of their graphs once captured, else eager):
    (act(t), record(t), final()), the policy half of step t, its storage half, and the critic pass
    after the last step. For benchmarks that time them alone; training calls collect()."""
    g = self.rollout_graphs
    if g:
      return (lambda t: g[0][t].replay()), (lambda t: g[1][t].replay()), g[2].replay
    return self._act, self._record, self._critic_pass

  @property
  def captured(self) -> dict[str, bool]:
    """Which parts run as CUDA graphs now: {"update": ..., "rollout": ...}."""
    return {"update": self.ppo.captured, "rollout": self.rollout_graphs is not None}

  @torch.no_grad()
  def collect(self) -> torch.Tensor:
    """Fill the rollout storage; returns V(s_T) (N,). No host synchronisation inside.

    With CUDA graphs, the first collect runs eagerly (it warms up every kernel) and the next one
    captures the policy's half-steps; a step is then three graph launches: policy, env, storage."""
    if self.use_graphs and self.rollout_graphs is None and self.collects > 0:
      self._capture_rollout()
    graphs = self.rollout_graphs
    for t in range(self.ppo_cfg.horizon):
      if self.dist.enabled:
        self.policy.update_normalizers(self.views["obs"], self.views["critic_obs"], self.dist)
      if graphs:
        graphs[0][t].replay()
      else:
        self._act(t)
      self.env.step()
      self.dist.all_reduce_(self.c_max_view, "max")  # c_max: moving average of the global batch max
      if graphs:
        graphs[1][t].replay()
      else:
        self._record(t)
    if graphs:
      graphs[2].replay()
    else:
      self._critic_pass()
    self.collects += 1
    return self.last_values

  def learn(self) -> list[dict]:
    from torch.utils.tensorboard import SummaryWriter

    if self.dist.is_main:
      self.dir.mkdir(parents=True, exist_ok=True)
      (self.dir / "config.json").write_text(json.dumps(self.config_dict, indent=2, default=str))
      self.writer = SummaryWriter(str(self.dir))
    self.env.pop_stats()
    if self._rng_to_restore is not None:  # last: nothing between here and the first step draws
      torch.set_rng_state(self._rng_to_restore["cpu"])
      if "cuda" in self._rng_to_restore and self.env.torch_device.type == "cuda":
        torch.cuda.set_rng_state(self._rng_to_restore["cuda"], self.env.torch_device)
      self._rng_to_restore = None
    with _StopOnSignals(announce=self.dist.is_main) as stop:
      self._loop(stop)
      self._stop_asked(stop)  # with several ranks: all end with the same signal, or none
      path = self._save_or_warn(final=True)
      self.dist.barrier()  # no rank ends (and has its spawner stop the others) before rank 0 has saved
    if self.writer is not None:
      self.writer.close()
    if stop.signum:
      raise Interrupted(stop.signum, self.iteration, path)
    return self.history

  def _stop_asked(self, stop: _StopOnSignals) -> bool:
    """Whether a signal asked to stop; with several ranks, whether any rank's did (all stop together)."""
    if not self.dist.enabled:
      return bool(stop.signum)
    flag = torch.tensor([float(stop.signum)], device=self.env.torch_device)
    asked = int(self.dist.all_reduce_(flag, "max")[0])
    # every rank decides on the reduced flag; a signal that arrived here during the reduction is kept
    # for the next check (overwriting it lost a SIGTERM that came to every rank in the reduction)
    stop.signum = max(stop.signum, asked)
    return bool(asked)

  def _loop(self, stop: _StopOnSignals) -> None:
    while self.iteration < self.run_cfg.max_iterations and not self._stop_asked(stop):
      if self.run_cfg.max_time_s is not None and self.elapsed_s >= self.run_cfg.max_time_s:
        break
      t0 = time.perf_counter()
      self.env.set_progress(self.progress())
      last_values = self.collect()
      if self.env.torch_device.type == "cuda":
        torch.cuda.synchronize(self.env.torch_device)
      t1 = time.perf_counter()
      info = self.ppo.update(self.rollout, last_values, self.progress())
      if self.env.torch_device.type == "cuda":
        torch.cuda.synchronize(self.env.torch_device)
      t2 = time.perf_counter()
      self.iteration += 1
      self._process_iterations += 1
      if self._process_iterations <= WARMUP_ITERATIONS:  # they learn, but their time is compilation
        self.warmup_s = self._rank0_clock(self.warmup_s + t2 - t0)
      else:
        self.elapsed_s = self._rank0_clock(self.elapsed_s + t2 - t0)
      self._log(info, t1 - t0, t2 - t1)
      if self.iteration % self.run_cfg.save_interval == 0:
        self._save_or_warn(final=False)

  def _rank0_clock(self, elapsed: float) -> float:
    """Rank 0's training time everywhere: the same progress, curricula and stopping iteration."""
    if not self.dist.enabled:
      return elapsed
    return float(self.dist.broadcast_(torch.tensor([elapsed], dtype=torch.float64, device=self.env.torch_device))[0])

  def _log(self, info: dict, t_collect: float, t_update: float) -> dict:
    stats, violated = self.env.pop_stats()
    if self.dist.enabled:  # global counts: every rank takes the same NaN/overflow decision
      both = torch.tensor(np.concatenate([stats, violated]), dtype=torch.float64, device=self.env.torch_device)
      both = self.dist.all_reduce_(both).cpu().numpy()
      stats, violated = both[: len(stats)], both[len(stats) :]
    steps = max(stats[Stat.STEPS], 1.0)
    if stats[Stat.NAN_WORLDS] / steps > self.run_cfg.max_nan_fraction:
      raise FloatingPointError(
        f"{int(stats[Stat.NAN_WORLDS])} of {int(steps)} world-steps had a non-finite state in iteration "
        f"{self.iteration}; stopping (last good checkpoint kept in {self.dir})"
      )
    if stats[Stat.OVERFLOW_WORLDS] / steps > self.run_cfg.max_overflow_fraction:
      raise OverflowError(
        f"contact/constraint buffers overflowed in {int(stats[Stat.OVERFLOW_WORLDS])} of {int(steps)} world-steps in iteration "
        f"{self.iteration}; raise --env.nconmax / --env.njmax (last good checkpoint kept in {self.dir})"
      )
    env_steps = self.global_batch
    episodes = max(stats[Stat.EPISODES], 1.0)
    row = {
      "iteration": self.iteration,
      "elapsed_s": self.elapsed_s,
      "warmup_s": self.warmup_s,
      "env_steps_per_s": env_steps / (t_collect + t_update),
      "collect_s": t_collect,
      "update_s": t_update,
      "reward": stats[Stat.REWARD_SUM] / steps,
      **{m.name: stats[Stat.SIZE + j] / steps for j, m in enumerate(self.env.task.metrics)},
      "delta": stats[Stat.DELTA_SUM] / steps,
      "episode_return": stats[Stat.RETURN_SUM] / episodes if stats[Stat.EPISODES] else float("nan"),
      "episode_length_s": stats[Stat.LENGTH_SUM] / episodes * self.env.policy_dt
      if stats[Stat.EPISODES]
      else float("nan"),
      "fall_rate": stats[Stat.FALLS] / steps,
      "overflow_rate": stats[Stat.OVERFLOW_WORLDS] / steps,
      "solver_limit_rate": stats[Stat.SOLVER_LIMIT] / steps,
      "nonfinite_worlds": stats[Stat.NAN_WORLDS],
      "progress": self.progress(),
      **info,
    }
    for term, sl in self.env.task.layout.slices().items():
      # violated elements of the constraint per world-step (its violation rate for one-element terms)
      row[f"violation/{term}"] = float(violated[sl].sum() / steps)
    row = {k: float(v) for k, v in row.items()}
    self.history.append(row)
    if self.writer is not None:
      for k, val in row.items():
        if k != "iteration":
          self.writer.add_scalar(k if "/" in k else f"train/{k}", val, self.iteration)
    if self.run_cfg.console and self.dist.is_main:
      if len(self.history) == 1:  # once: what the short names and figures mean
        terms = [t.name for t in self.env.task.layout.terms]
        metrics = "".join(f"{m.label} {m.doc}, " for m in self.env.task.metrics if m.console)
        print(
          f"legend: r reward per step, {metrics}delta mean CaT delta, "
          "ep mean episode length (- before any episode ended); violated constraint elements per 100 "
          "world-steps (several elements per constraint, so over 100 is possible): "
          + ", ".join(f"{_abbrev(t)} {t}" for t in terms)
          + "; shown only when not zero: MuJoCo-Warp's world-steps with overflowed contact/constraint "
          "buffers (ended like falls) and with its solver at its iteration limit, in %",
          flush=True,
        )
      viol = " ".join(f"{_abbrev(k[10:])}={100 * v:.1f}" for k, v in row.items() if k.startswith("violation/"))
      task = " ".join(f"{m.label} {row[m.name]:.3f}" for m in self.env.task.metrics if m.console)
      parts = [f"it {self.iteration:5d}", f"{row['env_steps_per_s']:9.0f} steps/s", f"r {row['reward']:.3f}", task,
               f"delta {row['delta']:.3f}", f"ep {_seconds(row['episode_length_s'])}", f"viol/100 {viol}"]  # fmt: skip
      print(" | ".join(p for p in parts if p) + _mjw_flags(row), flush=True)
    return row


def _seconds(x: float) -> str:
  """An episode length for the console: '-' before any episode has ended."""
  return f"{x:.1f}s" if math.isfinite(x) else "-"


def _mjw_flags(row: dict) -> str:
  """The iteration line's tail of faults, each shown only when it happened."""
  parts = []
  if row["nonfinite_worlds"]:
    parts.append(f"non-finite worlds reset: {int(row['nonfinite_worlds'])}")
  if row["overflow_rate"]:
    parts.append(f"overflow {100 * row['overflow_rate']:.2g}%")
  if row["solver_limit_rate"]:
    parts.append(f"solver limit {100 * row['solver_limit_rate']:.2g}%")
  return "".join(f" | {p}" for p in parts)


def _abbrev(name: str) -> str:
  """joint_upper -> ju, torque -> torq: short constraint names for the console line."""
  words = name.split("_")
  return "".join(w[0] for w in words) if len(words) > 1 else name[:4]


def config_to_dict(**parts) -> dict:
  return {k: dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v for k, v in parts.items()}
