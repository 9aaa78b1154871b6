"""Training loop: rollouts from the env's zero-copy views, CaT-PPO updates, logs and checkpoints."""

from __future__ import annotations

import json
import pathlib
import sys
import time

import numpy as np
import torch

from catwarp.capabilities import HasCurriculumState
from catwarp.checkpoints import (
  CHECKPOINT_VERSION,
  STATE_FILE,
  CheckpointError,
  CheckpointWriteError,
  check_fits,
  check_network,
  load_checkpoint,
  read_world_state,
  run_dir,
  save_checkpoint,
)
from catwarp.collector import Collector
from catwarp.config import AccelConfig, PPOConfig, RunConfig
from catwarp.console import TrainLog
from catwarp.distributed import SINGLE, Dist
from catwarp.env import Env
from catwarp.modules import ActorCritic
from catwarp.ppo import PPO
from catwarp.provenance import session
from catwarp.records import write_json
from catwarp.signals import Interrupted, StopOnSignals
from catwarp.stats import iteration_figures, stop_on_faults
from catwarp.symmetry import task_mirror
from catwarp.warmstart import load_actor

RUN_FILE = "run.json"
"""Beside model.pt: the run's provenance records (catwarp/provenance.py), rewritten at every save."""
WARMUP_ITERATIONS = 2
"""The first iterations of a process compile (Warp modules, torch.compile) and capture the CUDA
graphs: tens of seconds on a fresh machine, 1-2 s once cached. They count as iterations but not as training
time, so that a wall-time budget (run.max_time_s) buys the same training however warm the caches
are; their time is kept apart as warmup_s."""


def make_policy(env: Env, cfg: PPOConfig) -> ActorCritic:
  t = env.task
  return ActorCritic(
    t.num_obs, t.num_critic_obs, t.num_actions, cfg.actor_hidden, cfg.critic_hidden, cfg.init_std, cfg.normalize_obs
  ).to(env.torch_device)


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
    t0 = time.perf_counter()
    torch.manual_seed(env.cfg.seed)  # the env's seed is offset by rank: sampling differs per rank,
    self.policy = make_policy(env, ppo_cfg)
    t_policy = time.perf_counter()
    self.init_actor: dict | None = None  # where the actor started (--run.init-actor): source, task, iteration, lr
    if run_cfg.init_actor and not run_cfg.resume:  # a resume keeps the run's own actor
      self.init_actor = load_actor(self.policy, env, run_cfg.init_actor)
    dist.broadcast_module_(self.policy)  # the initial parameters do not
    mirror = task_mirror(env.task, env.mjm, env.torch_device) if ppo_cfg.symmetry_coef > 0 else None
    self.ppo = PPO(self.policy, ppo_cfg, env.torch_device, dist, accel, mirror)
    t_ppo = time.perf_counter()
    self._release_lr: float | None = None  # the lr to take when the critic warm-up ends (--run.init-actor)
    if self.init_actor is not None:
      self._announce_init_actor()
    self.global_batch = ppo_cfg.horizon * env.nworld * dist.world_size
    self.iteration = 0
    self.elapsed_s = 0.0  # training wall time: what max_time_s and the curricula count
    self.warmup_s = 0.0  # wall time of this process's first WARMUP_ITERATIONS iterations (compilation)
    self.bookkeeping_s = 0.0  # wall time between iterations: logging and the periodic checkpoints
    self._process_iterations = 0
    self.startup: dict[str, float] = {}  # this process's start-up in s by stage, set by the CLI
    self.history: list[dict] = []
    self.provenance: list[dict] = []  # one record per training process of this run (catwarp/provenance.py)
    self.dir = run_dir(run_cfg, env.task.name)
    self._rng_to_restore: dict | None = None  # state.pt's generators, set in learn() (resume)
    self.saved_iteration = 0  # the iteration of the last checkpoint written (rank 0)
    if run_cfg.resume:
      self._resume(run_cfg.resume)
      if self.iteration < ppo_cfg.critic_warmup_iterations and self._lr_from_source():  # resumed in the warm-up
        self._release_lr = float(self.init_actor["lr"])
    self.log: TrainLog | None = None  # rank 0's console and TensorBoard, from learn()
    t_resume = time.perf_counter()
    self.collector = Collector(env, self.policy, ppo_cfg.horizon, dist, accel)
    self.rollout = self.collector.rollout  # what the update reads
    # where this constructor's time went (the CLI's startup runner_s): the networks (on a GPU, torch's
    # first CUDA work), the update's optimiser and its set-up, a resumed checkpoint, the rollout storage
    self.init_stages_s = {
      "policy_s": t_policy - t0,
      "ppo_s": t_ppo - t_policy,
      "resume_s": t_resume - t_ppo,
      "collector_s": time.perf_counter() - t_resume,
    }

  def _lr_from_source(self) -> bool:
    """Whether the actor's first updates take the source run's last lr (run.init_actor_lr)."""
    r = self.init_actor
    return bool(r and "lr" in r and self.ppo_cfg.lr_schedule == "adaptive" and self.run_cfg.init_actor_lr)

  def _announce_init_actor(self) -> None:
    """After --run.init-actor: the adaptive lr takes the source's when the actor first learns (at
    once, or when the critic warm-up ends: the critic learns at --ppo.lr meanwhile), and rank 0 says
    where the actor came from in one line."""
    r, lr = self.init_actor, ""
    if self._lr_from_source():
      if self.ppo_cfg.critic_warmup_iterations > 0:
        self._release_lr = float(r["lr"])
        lr = f"; the adaptive lr takes the source's {r['lr']:.3g} when the critic warm-up ends"
      else:
        self.ppo.set_lr(r["lr"])
        lr = f"; the adaptive lr starts at the source's {r['lr']:.3g}"
      lr += " (--run.no-init-actor-lr: --ppo.lr)"
    if self.dist.is_main:
      print(
        f"catwarp: the actor starts from {r['source']} (a {r['task']} run at iteration {r['iteration']}); "
        f"the critic starts fresh{lr}",
        file=sys.stderr,
        flush=True,
      )

  # -- checkpoints ------------------------------------------------------------------------------------

  def payload(self) -> dict:
    t = self.env.task
    curriculum = None  # this rank's, for a resume on fresh worlds (HasCurriculumState): the terrain levels
    if isinstance(t, HasCurriculumState):
      with self.env.scoped():
        curriculum = t.curriculum_state(self.env.io)
    return {
      "version": CHECKPOINT_VERSION,
      "task": t.name,
      "num_obs": t.num_obs,
      "num_critic_obs": t.num_critic_obs,
      "num_actions": t.num_actions,
      "iteration": self.iteration,
      "elapsed_s": self.elapsed_s,
      "warmup_s": self.warmup_s,
      "bookkeeping_s": self.bookkeeping_s,
      "startup": self.startup,
      "runner_stages": self.init_stages_s,  # this process's, as startup
      "ppo_stages": self.ppo.init_stages_s,  # ppo_s split
      "policy": self.policy.state_dict(),
      "optimizer": self.ppo.optimizer.state_dict(),
      "lr": self.ppo.lr,
      "c_max": self.env.c_max.numpy(),
      "config": self.config_dict,
      "history": self.history,
      "provenance": self._provenance(),
      "curriculum": curriculum,
      "init_actor": self.init_actor,
    }

  def _provenance(self) -> list[dict]:
    """The run's records, this process's last (opened by learn()) with the iterations trained so far."""
    if self.provenance:
      self.provenance[-1]["to_iteration"] = self.iteration
    return self.provenance

  def _write_run_file(self) -> None:
    """run.json in the run folder: the task and every process's record, for a reader without torch
    (the checkpoint holds the same list); a failed write is said in one line and costs nothing else."""
    try:
      write_json(self.dir / RUN_FILE, {"task": self.env.task.name, "provenance": self._provenance()})
    except OSError as e:
      print(f"catwarp: warning: could not write {self.dir / RUN_FILE} ({e.strerror or e})", file=sys.stderr, flush=True)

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
      self._write_run_file()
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

  def _resume_state(self, source: str, iteration: int, curriculum: dict | None) -> None:
    """The worlds and generators of state.pt beside the checkpoint, when they are of its iteration
    and fit this env; otherwise the worlds start from fresh resets, which is said in one line, on
    the checkpoint's curriculum state where the task keeps one (HasCurriculumState)."""
    state, why = read_world_state(source, iteration, several_ranks=self.dist.enabled)
    if state is not None:
      why = self.env.load_state_dict(state["env"])
      if why is None:
        self._rng_to_restore = state["rng"]
        return
      why = f"its {STATE_FILE} does not fit this env: {why}"
    task = self.env.task
    if curriculum and isinstance(task, HasCurriculumState):
      with self.env.scoped():
        why += "; " + task.restore_curriculum_state(self.env.io, curriculum)
      self.env.reset()  # every world spawns on its restored tile
    if self.dist.is_main:  # even without the console: the run will not repeat the uninterrupted one
      print(f"catwarp: resuming with fresh worlds: {why}", file=sys.stderr, flush=True)

  def _resume(self, source: str) -> None:
    payload = load_checkpoint(source, self.env.torch_device)
    check_fits(payload, self.env, source)
    check_network(payload, self.policy, source)
    try:
      self.policy.load_state_dict(payload["policy"])
      if payload["optimizer"] is not None:
        self.ppo.load_optimizer_state(payload["optimizer"])
      elif self.dist.is_main:  # catwarp.checkpoints.without_optimizer
        print(f"catwarp: {source} keeps no optimizer state: Adam starts afresh", file=sys.stderr, flush=True)
    except (RuntimeError, ValueError, KeyError) as e:
      raise CheckpointError(f"checkpoint {source} does not fit the network: {str(e).splitlines()[0]}") from e
    self.ppo.set_lr(payload["lr"])
    self.iteration = int(payload["iteration"])
    self.saved_iteration = self.iteration
    self.elapsed_s = float(payload.get("elapsed_s", 0.0))
    self.warmup_s = float(payload.get("warmup_s", 0.0))
    self.bookkeeping_s = float(payload.get("bookkeeping_s", 0.0))  # absent in older checkpoints
    self.history = list(payload.get("history", []))
    self.provenance = [dict(r) for r in payload.get("provenance", [])]  # absent in older checkpoints
    self.init_actor = payload.get("init_actor")
    self.env.c_max.assign(np.asarray(payload["c_max"], np.float32))
    self.env.c_max_initialized.fill_(1)
    self._resume_state(source, self.iteration, payload.get("curriculum"))

  # -- training -----------------------------------------------------------------------------------------

  def progress(self) -> float:
    """The larger of iteration / max_iterations and elapsed_s / max_time_s, at most 1 and at least
    --run.progress-floor."""
    p = self.iteration / self.run_cfg.max_iterations
    if self.run_cfg.max_time_s is not None:
      p = max(p, self.elapsed_s / self.run_cfg.max_time_s)
    return max(self.run_cfg.progress_floor, min(1.0, p))

  @property
  def captured(self) -> dict[str, bool]:
    """Which parts run as CUDA graphs now: {"update": ..., "rollout": ...}."""
    return {"update": self.ppo.captured, "rollout": self.collector.rollout_graphs is not None}

  def collect(self) -> torch.Tensor:
    """One rollout into self.rollout (Collector.collect); returns V(s_T) (N,)."""
    return self.collector.collect()

  def learn(self) -> list[dict]:
    if self.dist.is_main:
      self.dir.mkdir(parents=True, exist_ok=True)
      (self.dir / "config.json").write_text(json.dumps(self.config_dict, indent=2, default=str))
      env = self.env
      self.provenance.append(session(str(env.torch_device), env.nworld, self.dist.world_size, self.iteration))
      self._write_run_file()
      self.log = TrainLog(self.dir, self.env.task, self.run_cfg.console, tensorboard=True)
      self.log.describe(self.config_dict, self.provenance[-1], self.iteration)
    self.env.pop_stats()
    if self._rng_to_restore is not None:  # last: nothing between here and the first step draws
      torch.set_rng_state(self._rng_to_restore["cpu"])
      if "cuda" in self._rng_to_restore and self.env.torch_device.type == "cuda":
        torch.cuda.set_rng_state(self._rng_to_restore["cuda"], self.env.torch_device)
      self._rng_to_restore = None
    with StopOnSignals(announce=self.dist.is_main) as stop:
      self._loop(stop)
      self._stop_asked(stop)  # with several ranks: all end with the same signal, or none
      path = self._save_or_warn(final=True)
      self.dist.barrier()  # no rank ends (and has its spawner stop the others) before rank 0 has saved
    if self.log is not None:
      self.log.close()
    if stop.signum:
      raise Interrupted(stop.signum, self.iteration, path)
    return self.history

  def _stop_asked(self, stop: StopOnSignals) -> bool:
    """Whether a signal asked to stop; with several ranks, whether any rank's did (all stop together)."""
    if not self.dist.enabled:
      return bool(stop.signum)
    flag = torch.tensor([float(stop.signum)], device=self.env.torch_device)
    asked = int(self.dist.all_reduce_(flag, "max")[0])
    # every rank decides on the reduced flag; a signal that arrived here during the reduction is kept
    # for the next check (overwriting it lost a SIGTERM that came to every rank in the reduction)
    stop.signum = max(stop.signum, asked)
    return bool(asked)

  def _loop(self, stop: StopOnSignals) -> None:
    while self.iteration < self.run_cfg.max_iterations and not self._stop_asked(stop):
      if self.run_cfg.max_time_s is not None and self.elapsed_s >= self.run_cfg.max_time_s:
        break
      t0 = time.perf_counter()
      self.env.set_progress(self.progress())
      frozen = self.iteration < self.ppo_cfg.critic_warmup_iterations
      if not frozen and self._release_lr is not None:  # the actor's first update: the source's lr
        self.ppo.set_lr(self._release_lr)
        self._release_lr = None
      self.ppo.freeze_actor(frozen)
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
      self.bookkeeping_s += time.perf_counter() - t2  # outside the training clock, but the user waits for it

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
    stop_on_faults(stats, self.run_cfg, self.iteration, self.dir)
    row = {
      "iteration": self.iteration, "elapsed_s": self.elapsed_s, "warmup_s": self.warmup_s,
      "env_steps_per_s": self.global_batch / (t_collect + t_update), "collect_s": t_collect, "update_s": t_update,
      **iteration_figures(stats, violated, self.env.task, self.env.policy_dt),
      "progress": self.progress(), **info,
    }  # fmt: skip
    row = {k: float(v) for k, v in row.items()}
    self.history.append(row)
    if self.log is not None:
      self.log.write(row, self.iteration)
    return row
