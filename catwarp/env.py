"""Vectorised environment: nworld MuJoCo-Warp worlds of one task, stepped by one captured graph.

Every buffer is a Warp array allocated once; `Env.view(name)` gives the zero-copy torch tensor.
One `step()` is: actions -> PD targets, `decimation` physics steps, the task's kernels (rewards,
constraints, terminations), CaT delta and c_max, episode bookkeeping, resets, observations.

Buffers (N = nworld):
  actions (N, na), last_actions (N, na), obs (N, nobs), critic_obs (N, ncobs), terminal_obs (N, ncobs)
  reward (N,), delta (N,), c (N, ncstr), done / terminated / timeout / nonfinite (N,) int32
  metrics (N, max(nmetric, 1)): the task's per-step figures (Task.metrics), written by its kernels
  c_max / p_max (ncstr,); per-world sums since the last pop_stats: stats (N, Stat.SIZE + nmetric), violated (N, ncstr)
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable
from typing import Any, Protocol

import mujoco
import mujoco_warp as mjw
import numpy as np
import torch
import warp as wp

from catwarp import cat as cat_host
from catwarp.config import INT32_MAX, CaTConfig, EnvConfig
from catwarp.kernels import cat as cat_k
from catwarp.kernels import mdp
from catwarp.kernels.constraints import Layout


def scoped(device: str, stream) -> contextlib.ExitStack:
  """A context with Warp's device (and stream, when not None) set, for launches in order with the env's."""
  stack = contextlib.ExitStack()
  stack.enter_context(wp.ScopedDevice(device))
  if stream is not None:
    stack.enter_context(wp.ScopedStream(stream))
  return stack


@dataclasses.dataclass(frozen=True)
class Metric:
  """A per-world figure that a task writes every step into `env.metrics[:, j]`, j its place in
  `Task.metrics`. Training logs its mean over the iteration's world-steps as `name` (TensorBoard
  train/NAME) and prints it as `label`; evaluation reports its mean over alive steps."""

  name: str
  label: str
  doc: str
  """What it is, with its unit: for the console's legend."""
  console: bool = True
  """Printed in the console's iteration line (off: TensorBoard and the run's history only, for
  figures that come in families, such as the share of worlds on each terrain level)."""
  per_world: bool = True
  """Meaningful in one world (off: only its mean over the worlds is, as for a one-hot share or a
  kind's mean level weighted by nworld / the kind's worlds; the viewer and recordings leave it out)."""


@dataclasses.dataclass(frozen=True)
class TaskBuffers:
  """What a task's methods may touch, handed to each of them by Env (N = nworld, na = num_actions).

  Read only: mjm, m, the sizes and clocks, actions / last_actions (N, na) (a_t and a_{t-1}, clipped
  as applied), done (N,) int (the worlds that ended this step), step_counter (1,) int (env steps so
  far, a random-stream key), episode_step (N,) int. Written by the task, each by the method that
  says so below: d's qpos / qvel (reset), reward (N,), c (N, ncstr) in the order of `Task.layout`,
  terminated (N,) int, metrics (N, >= nmetric), obs (N, nobs) and critic_obs (N, ncobs; the same
  buffer as obs unless the task declares num_critic_obs != num_obs).
  """

  mjm: mujoco.MjModel
  m: mjw.Model
  d: mjw.Data
  nworld: int
  policy_dt: float
  """Seconds per policy step (physics timestep x decimation)."""
  seed: int
  cat: CaTConfig
  """The CaT curricula's settings (late_start/late_end for ramped limits)."""
  device: str
  stream: Any
  """The env's Warp stream (None on the CPU): launch on it, as the captured step does."""
  step_counter: wp.array
  episode_step: wp.array
  actions: wp.array
  last_actions: wp.array
  done: wp.array
  reward: wp.array
  c: wp.array
  terminated: wp.array
  metrics: wp.array
  obs: wp.array
  critic_obs: wp.array

  def scoped(self):
    """Device and stream for a launch outside the env's own step (set_commands, say)."""
    return scoped(self.device, self.stream)


class Task(Protocol):
  """What a task supplies to `Env`: data (sizes, layout, metrics) plus launches of its kernels.

  Every method gets the TaskBuffers it may touch (`io`), not the Env; those that run inside the
  captured step (evaluate, observe, reset) may only launch kernels and must not synchronise.
  """

  name: str
  num_actions: int
  """na: the action vector's size (the actuators it drives: actuator_ids)."""
  num_obs: int
  """The actor's observation size."""
  num_critic_obs: int
  """The critic's; != num_obs makes an asymmetric critic, whose input observe writes to io.critic_obs
  (so does an optional `separate_critic_obs = True`: a critic of the actor's size that sees other
  values, e.g. the noise-free ones)."""
  layout: Layout
  """The constraint terms, in the order of c's last axis."""
  action_scale: float
  action_clip: float
  nconmax: int
  njmax: int
  metrics: tuple[Metric, ...]
  """The per-step figures it writes to io.metrics[:, j] (logged, printed and evaluated by name)."""
  batched_fields: tuple[str, ...]
  """Optional (default none): mujoco_warp Model fields (batchable, `*` leading axis) given one row
  per world, which the task then writes in place (domain randomisation)."""

  # optional: `warp_modules`, the static Warp modules (Python module names) one step of the task
  # loads, which EnvConfig.compile_workers compiles in parallel up front; `config_state`, {name of
  # one of its Warp arrays: the CLI option that sets it}, arrays its options fill, which a resumed
  # state (Env.load_state_dict) must match

  def build_model(self) -> mujoco.MjModel:
    """The MuJoCo model, with a keyframe 0 that resets start from and whose ctrl the undriven hold."""
    ...

  def actuator_ids(self, mjm: mujoco.MjModel) -> np.ndarray:
    """(na,) the actuator each action element drives."""
    ...

  def setup(self, io: TaskBuffers) -> None:
    """Once, before the first reset: allocate the task's own buffers (sized io.nworld)."""
    ...

  def evaluate(self, io: TaskBuffers) -> None:
    """After the physics steps, from (s_{t+1}, a_t, a_{t-1}): write io.reward, io.c, io.terminated
    and io.metrics for every world."""
    ...

  def observe(self, io: TaskBuffers, only_reset: bool) -> None:
    """Write io.obs (and io.critic_obs when asymmetric) from the state: for every world, or with
    only_reset only for the worlds with io.done set (after their reset)."""
    ...

  def reset(self, io: TaskBuffers, mask: wp.array) -> None:
    """Write the start state (io.d.qpos, io.d.qvel) and the task's own per-episode state of the
    worlds with mask[w] != 0 ((N,) int)."""
    ...

  def set_progress(self, io: TaskBuffers, progress: float) -> None:
    """Training progress in [0, 1] for the task's curricula; outside the captured step, in place."""
    ...


@dataclasses.dataclass(frozen=True)
class TaskEntry:
  """A task as the registry (`catwarp.tasks.TASKS`) knows it: its name, its config and how to build it.

  `config` is a dataclass whose fields are the task's option sections, each a dataclass with a
  `validate()` (G1FlatConfig: `velocity`, `robot`, shown as `--velocity.*` and `--robot.*`); `build`
  turns one instance into the `Task`. A checkpoint stores `name` and the sections at the top level
  of its config, beside env, cat, ppo and run.
  """

  name: str
  config: type
  build: Callable[[Any], Task]
  summary: str
  """One line for `catwarp train --help`."""

  def sections(self) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(self.config))

  def validate(self, config) -> None:
    for name in self.sections():
      getattr(config, name).validate()

  def config_from_dict(self, stored: dict, **replace: dict):
    """The config from a checkpoint's stored sections (lists become tuples), with `replace[section]`
    fields put over them. A section missing or empty takes the task's default (g1-rough's robot: 8
    iterations, no arm colliders); a field missing from a stored section takes its class's default,
    which keeps the behaviour of a checkpoint older than the field (a g1-rough policy trained with
    arm colliders keeps them). TypeError names a field that does not fit."""
    default, parts = self.config(), {}
    for name in self.sections():
      section = getattr(default, name)
      if stored.get(name):
        section = type(section)(**{k: tuple(v) if isinstance(v, list) else v for k, v in stored[name].items()})
      parts[name] = dataclasses.replace(section, **replace.get(name, {}))
    return self.config(**parts)


def resolve_device(device: str | None) -> str:
  if device is None:
    return "cuda:0" if wp.is_cuda_available() else "cpu"
  if device.startswith("cuda") and not wp.is_cuda_available():
    raise ValueError(f"device {device!r} asked for, but Warp finds no CUDA device")
  return device


class Env:
  def __init__(self, task: Task, cfg: EnvConfig, cat: CaTConfig | None = None):
    cfg.validate()
    self.task, self.cfg, self.cat = task, cfg, cat or CaTConfig()
    self.cat.validate()
    self.device = resolve_device(cfg.device)
    self.torch_device = torch.device(self.device)
    self.nworld = cfg.nworld
    self.mjm = task.build_model()
    self.policy_dt = self.mjm.opt.timestep * cfg.decimation
    self.max_episode_steps = max(1, int(round(cfg.episode_length_s / self.policy_dt)))
    if self.max_episode_steps > INT32_MAX // 2:  # the episode clock is an int32 on the device
      raise ValueError(
        f"--env.episode-length-s {cfg.episode_length_s} is {self.max_episode_steps} policy steps, over the int32 clock"
      )
    self.stream = None
    self._views: dict[str, torch.Tensor] = {}
    if self.device.startswith("cuda"):
      # One non-default stream for Warp and torch alike: graphs cannot be captured on the legacy
      # default stream, and sharing the stream orders our kernels and the PPO's without syncs.
      self.stream = wp.get_stream(self.device)
      torch.cuda.set_stream(wp.stream_to_torch(self.stream))
    with self.scoped():
      self._preload_modules(cfg.compile_workers)
      # Model fields the task randomises per world get a leading nworld axis (Task.batched_fields)
      batched = {f: cfg.nworld for f in getattr(task, "batched_fields", ())}
      self.m = mjw.put_model(self.mjm, batch_sizes=batched)
      # mujoco_warp prints from its kernels for every world that overflows or hits an iteration limit,
      # which floods the console at thousands of worlds. Its per-world flags (d.overflow) are set
      # either way: done_kernel counts them (Stat.OVERFLOW_WORLDS, Stat.SOLVER_LIMIT), the runner
      # reports them in the iteration line and stops on overflows that are not rare.
      self.m.opt.warn_overflow = 0
      if cfg.broadphase != "auto":
        self.m.opt.broadphase = mjw.BroadphaseType[cfg.broadphase.upper()]
      self.d = mjw.make_data(
        self.mjm, nworld=cfg.nworld, nconmax=cfg.nconmax or task.nconmax, njmax=cfg.njmax or task.njmax
      )
      self._allocate()
      self.io = TaskBuffers(
        mjm=self.mjm, m=self.m, d=self.d, nworld=self.nworld, policy_dt=self.policy_dt, seed=cfg.seed, cat=self.cat,
        device=self.device, stream=self.stream, step_counter=self.step_counter, episode_step=self.episode_step,
        actions=self.actions, last_actions=self.last_actions, done=self.done, reward=self.reward, c=self.c,
        terminated=self.terminated, metrics=self.metrics, obs=self.obs, critic_obs=self.critic_obs,
      )  # fmt: skip
      task.setup(self.io)
    self.set_progress(0.0)
    self.reset()
    self.graph = None
    if cfg.graph:
      self._capture()

  def _preload_modules(self, workers: int) -> None:
    """Compile the task's static Warp modules on `workers` threads before anything launches (the
    native compilers release the GIL); modules already loaded from the cache cost nothing."""
    names = getattr(self.task, "warp_modules", ())
    if workers < 1 or not names:
      return
    import importlib

    modules = [wp.get_module(importlib.import_module(n).__name__) for n in names]
    wp.force_load(self.device, modules=modules, max_workers=workers)

  # -- buffers -------------------------------------------------------------------------------------

  def _allocate(self) -> None:
    n, t = self.nworld, self.task
    nc = t.layout.size
    # (nu,): the action index driving each actuator, -1 for those that hold the keyframe's ctrl
    actuator_action = np.full(self.mjm.nu, -1, np.int32)
    actuator_action[np.asarray(t.actuator_ids(self.mjm), np.int64)] = np.arange(t.num_actions, dtype=np.int32)
    self.actuator_action = wp.array(actuator_action, dtype=int)
    self.default_ctrl = wp.array(self.mjm.key_ctrl[0].astype(np.float32), dtype=float)
    self.actions = wp.zeros((n, t.num_actions), dtype=float)
    self.last_actions = wp.zeros((n, t.num_actions), dtype=float)
    self.obs = wp.zeros((n, t.num_obs), dtype=float)
    shared = t.num_critic_obs == t.num_obs and not getattr(t, "separate_critic_obs", False)
    self.critic_obs = self.obs if shared else wp.zeros((n, t.num_critic_obs), dtype=float)
    self.terminal_obs = wp.zeros((n, t.num_critic_obs), dtype=float)
    self.reward = wp.zeros(n, dtype=float)
    self.delta = wp.zeros(n, dtype=float)
    self.c = wp.zeros((n, nc), dtype=float)
    self.c_max = wp.zeros(nc, dtype=float)
    self.batch_max = wp.zeros(nc, dtype=float)
    self.c_max_initialized = wp.zeros(nc, dtype=int)
    self.violated = wp.zeros((n, nc), dtype=float)
    self.p_max = wp.zeros(nc, dtype=float)
    self.terminated = wp.zeros(n, dtype=int)
    self.nonfinite = wp.zeros(n, dtype=int)
    self.done = wp.zeros(n, dtype=int)
    self.timeout = wp.zeros(n, dtype=int)
    self.episode_step = wp.zeros(n, dtype=int)
    self.episode_return = wp.zeros(n, dtype=float)
    self.nmetric = len(t.metrics)
    self.metrics = wp.zeros((n, max(self.nmetric, 1)), dtype=float)
    self.stats = wp.zeros((n, mdp.Stat.SIZE + self.nmetric), dtype=float)
    self.step_counter = wp.zeros(1, dtype=int)
    self.all_worlds = wp.ones(n, dtype=int)

  def view(self, name: str) -> torch.Tensor:
    """Zero-copy torch tensor of the Warp buffer `name` (same memory; valid for the env's lifetime)."""
    if name not in self._views:
      self._views[name] = wp.to_torch(getattr(self, name), requires_grad=False)
    return self._views[name]

  def scoped(self):
    """Device and stream of the env's launches: `with env.scoped():` around launches of one's own, a
    capture (capture_graph) or Warp's activity timing, so that they run in order with the env step."""
    return scoped(self.device, self.stream)

  def capture_graph(self, body):
    """body() (launches only, no host synchronisation) captured once as a Warp graph on the env's
    device and stream; replay it with replay_graph. Benchmarks capture parts of the step this way."""
    with self.scoped(), wp.ScopedCapture(device=self.device, stream=self.stream) as capture:
      body()
    return capture.graph

  def replay_graph(self, graph) -> None:
    """Launch a graph of capture_graph (asynchronous, on the env's stream)."""
    with self.scoped():
      wp.capture_launch(graph)

  # -- stepping ------------------------------------------------------------------------------------

  def _launch(self, kernel, dim, inputs):
    wp.launch(kernel, dim=dim, inputs=inputs, device=self.device)

  def step_launches(self, physics: bool = True) -> None:
    """The launches of one policy step, without synchronisation (what `step` replays as one graph):
    ctrl from the actions, `decimation` physics steps, then every kernel of the task and CaT.
    physics=False leaves the physics out (the benchmark times the env's own kernels so). Call it
    inside `scoped()`; step() is the way to advance the env."""
    n, t, d = self.nworld, self.task, self.d
    self._launch(
      mdp.actions_to_ctrl_kernel,
      (n, self.mjm.nu),
      [self.actuator_action, self.default_ctrl, t.action_scale, t.action_clip, self.actions, d.ctrl],
    )
    for _ in range(self.cfg.decimation if physics else 0):
      mjw.step(self.m, d)
    t.evaluate(self.io)  # reward, c, terminated from (s_{t+1}, a_t, a_{t-1})
    nc = t.layout.size
    self._launch(
      mdp.nonfinite_kernel,
      n,
      [self.mjm.nq, self.mjm.nv, nc, d.qpos, d.qvel, self.reward, self.c, self.terminated, self.nonfinite, self.stats],
    )
    self._launch(cat_k.batch_max_kernel, (n, nc), [self.c, self.batch_max, self.violated])
    self._launch(cat_k.cmax_update_kernel, nc, [self.cat.tau, self.batch_max, self.c_max_initialized, self.c_max])
    self._launch(cat_k.delta_kernel, n, [nc, self.p_max, self.c_max, self.c, self.delta])
    self._launch(
      mdp.done_kernel,
      n,
      [
        self.max_episode_steps, self.nmetric, self.terminated, self.reward, self.delta, self.metrics, d.overflow,
        self.episode_step, self.episode_return, self.done, self.timeout, self.stats,
      ],
    )  # fmt: skip
    self._launch(mdp.last_action_kernel, (n, t.num_actions), [self.actions, t.action_clip, self.last_actions])
    t.observe(self.io, only_reset=False)
    wp.copy(self.terminal_obs, self.critic_obs)  # s_{t+1} (with a_t) before reset, to bootstrap time-outs
    self._launch(mdp.clear_rows_kernel, self.terminal_obs.shape, [self.nonfinite, self.terminal_obs])
    self._reset_masked(self.done)
    t.observe(self.io, only_reset=True)

  def _reset_masked(self, mask: wp.array) -> None:
    self._launch(
      mdp.reset_physics_kernel,
      self.nworld,
      [
        self.mjm.nv,
        self.mjm.nbody,
        self.task.num_actions,
        mask,
        self.d.qacc_warmstart,
        self.d.xfrc_applied,
        self.last_actions,
      ],
    )
    self.task.reset(self.io, mask)
    self._launch(mdp.tick_kernel, 1, [self.step_counter])

  def _capture(self) -> None:
    with self.scoped():
      self.step_launches()  # compile every module before capture
      with wp.ScopedCapture(device=self.device, stream=self.stream) as capture:
        self.step_launches()
      self.graph = capture.graph
      for a in (self.c_max, self.c_max_initialized, self.batch_max, self.stats, self.violated, self.step_counter):
        a.zero_()
    self.reset()

  def step(self, actions: torch.Tensor | None = None) -> None:
    """Advance every world by one policy step. `actions` (N, na) is copied into the actions buffer."""
    if actions is not None:
      self.view("actions").copy_(actions)
    with self.scoped():
      if self.graph is not None:
        wp.capture_launch(self.graph)
      else:
        self.step_launches()

  def reset(self) -> None:
    """Reset every world; episode clocks start staggered so time-outs do not come all at once."""
    with self.scoped():
      self._reset_masked(self.all_worlds)
      if self.cfg.stagger_episodes:
        rng = np.random.default_rng(self.cfg.seed)
        self.episode_step.assign(rng.integers(0, self.max_episode_steps, self.nworld).astype(np.int32))
      else:
        self.episode_step.zero_()
      self.last_actions.zero_()
      self.done.assign(np.ones(self.nworld, np.int32))
      self.task.observe(self.io, only_reset=False)
      self.done.zero_()
      self.episode_return.zero_()
      mjw.forward(self.m, self.d)

  def set_progress(self, progress: float) -> None:
    """Training progress in [0, 1] drives p_max and the task's curricula (written in place)."""
    self.progress = float(progress)
    with self.scoped():
      self.p_max.assign(cat_host.p_max_vector(self.task.layout, self.cat, progress))
      self.task.set_progress(self.io, progress)

  # -- state, for checkpoints ------------------------------------------------------------------------

  # MuJoCo-Warp Data fields that carry a world from one policy step to the next (MuJoCo's integration
  # state and the solver's warm start); the rest of Data is recomputed by the next physics step.
  DATA_STATE = ("time", "qpos", "qvel", "act", "qacc_warmstart", "ctrl", "qfrc_applied", "xfrc_applied",
                "mocap_pos", "mocap_quat", "eq_active", "userdata")  # fmt: skip

  def _state_arrays(self) -> dict[str, wp.array]:
    """Every buffer whose contents the next step depends on: the Data state above, then every Warp
    array of the env and of its task, those inside the task's kernel structs too (FeetState's,
    ConstraintLimits'; constants among them cost little and are checked on load)."""
    out = {f"data.{k}": getattr(self.d, k) for k in self.DATA_STATE if getattr(self.d, k, None) is not None}
    for prefix, owner in (("env", self), ("task", self.task)):
      for k, v in vars(owner).items():
        if isinstance(v, wp.array) and v.size:
          out[f"{prefix}.{k}"] = v
        elif wp.types.is_struct(v):  # a struct instance: its array fields, by name
          for field in v._cls.vars:  # the struct type's fields (Warp keeps it on each instance)
            a = getattr(v, field)
            if isinstance(a, wp.array) and a.size:
              out[f"{prefix}.{k}.{field}"] = a
    return out

  def state_dict(self) -> dict[str, np.ndarray]:
    """The worlds' full state at a policy-step boundary, as numpy arrays: with it, stepping on from
    load_state_dict gives the numbers stepping on from here would (same device, same actions)."""
    with self.scoped():
      return {k: v.numpy().copy() for k, v in self._state_arrays().items()}

  def load_state_dict(self, state: dict[str, np.ndarray]) -> str | None:
    """Write a state_dict back in place (captured graphs stay valid). Returns None, or (writing
    nothing) why it does not fit this env: another world count, task or model."""
    arrays = self._state_arrays()
    if set(state) != set(arrays):
      return f"it holds other buffers ({', '.join(sorted(set(state) ^ set(arrays))[:3])})"
    for k, v in arrays.items():
      want = tuple(v.shape) + tuple(getattr(v.dtype, "_shape_", ()))  # a vector dtype adds its length
      if tuple(state[k].shape) != want:
        return f"{k} has shape {tuple(state[k].shape)}, this env's {want}"
    # arrays the task sets from its options (its worlds' terrain kinds, say): a state of other options
    # would bring the old values back over the options named now
    with self.scoped():
      for name, option in getattr(self.task, "config_state", {}).items():
        if not np.array_equal(state[f"task.{name}"], arrays[f"task.{name}"].numpy()):
          return f"its task.{name} is of other options than this run's ({option})"
    with self.scoped():
      for k, v in arrays.items():
        v.assign(state[k])
    return None

  def pop_stats(self) -> tuple[np.ndarray, np.ndarray]:
    """(stats (Stat.SIZE + nmetric,), violated world-steps per constraint element (ncstr,)) since the last call:
    the per-world rows summed over worlds (in float64, one device-to-host copy), then zeroed."""
    with self.scoped():
      # nansum: a task's own statistic of a world's non-finite step is NaN (that world is counted in
      # NAN_WORLDS and reset); it must not wipe out the other worlds' sums
      stats = self.view("stats").to(torch.float64).nansum(0)
      sums = torch.cat([stats, self.view("violated").sum(0, dtype=torch.float64)])
      host = sums.cpu().numpy()
      self.stats.zero_()
      self.violated.zero_()
    k = mdp.Stat.SIZE + self.nmetric
    return host[:k], host[k:]

  def contact_usage(self) -> tuple[int, int]:
    """(contacts in the pool after the last step, pool size)."""
    return int(self.d.nacon.numpy()[0]), int(self.d.naconmax)

  def narrowphase_pairs(self) -> int:
    """Geom pairs that MuJoCo-Warp's broadphase passed to its narrowphase in the last collision
    pass, all worlds together (the narrowphase's work: each pair is one thread of its kernels)."""
    return int(self.d.ncollision.numpy()[0])
