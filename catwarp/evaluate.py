"""Evaluation protocol (paper Sec. V-A): fixed command, N trials of T seconds, deterministic policy.

Each world is one trial from a fresh reset; it ends at its first fall or at the time-out. Reported:
the mean of each of the task's metrics over alive steps (the velocity tasks': the linear tracking term
of r_vel and its error), the fall rate, and per constraint the share of alive steps in which any of its
elements was violated (hard and soft summaries too).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import torch

from catwarp.capabilities import Commanded, FixableCommands, Mirrored
from catwarp.checkpoints import CheckpointError, check_fits, load_checkpoint
from catwarp.config import CaTConfig, EnvConfig, PPOConfig, ppo_fields
from catwarp.env import Env
from catwarp.runner import make_policy
from catwarp.symmetry import Symmetrised, task_mirror


@dataclasses.dataclass
class EvalResult:
  trials: int
  duration_s: float
  command: tuple[float, float, float]
  metrics: dict[str, float]
  """The task's metrics (Task.metrics) averaged over alive steps."""
  falls: float
  hard_violation_rate: float
  soft_violation_rate: float
  violation_rate: dict[str, float]
  mean_episode_s: float
  wall_s: float


@torch.no_grad()
def evaluate_policy(env: Env, policy, steps: int, on_step: Callable[[], None] | None = None) -> EvalResult:
  """Runs `steps` policy steps of every world of a freshly reset env (no staggered clocks);
  on_step() after each (a recording's capture)."""
  t0 = time.perf_counter()
  dev = env.torch_device
  layout = env.task.layout
  env.set_progress(1.0)
  env.reset()
  obs, done, timeout = env.view("obs"), env.view("done"), env.view("timeout")
  c = env.view("c")
  metrics = env.view("metrics")[:, : env.nmetric]
  alive = torch.ones(env.nworld, dtype=torch.bool, device=dev)
  fell = torch.zeros(env.nworld, dtype=torch.bool, device=dev)
  alive_steps = torch.zeros((), device=dev)
  metric_sums = torch.zeros(env.nmetric, device=dev)
  slices = layout.slices()
  hard = torch.tensor([t.hard for t in layout.terms for _ in range(t.size)], device=dev)
  per_term = {k: torch.zeros((), device=dev) for k in slices}
  hard_sum, soft_sum = torch.zeros((), device=dev), torch.zeros((), device=dev)
  lengths = torch.zeros(env.nworld, device=dev)
  for _ in range(steps):
    env.step(policy.mu(obs))
    if on_step is not None:
      on_step()
    a = alive.float()
    alive_steps += a.sum()
    lengths += a
    metric_sums += (metrics * a[:, None]).sum(0)
    viol = c > 0
    for k, sl in slices.items():
      per_term[k] += (viol[:, sl].any(-1).float() * a).sum()
    hard_sum += ((viol & hard).any(-1).float() * a).sum()
    soft_sum += ((viol & ~hard).any(-1).float() * a).sum()
    ended = done.bool() & alive
    fell |= ended & ~timeout.bool()
    alive &= ~done.bool()
  n = max(float(alive_steps), 1.0)
  cmd = tuple(float(x) for x in env.task.command_range()[0]) if isinstance(env.task, Commanded) else (0.0, 0.0, 0.0)
  return EvalResult(
    trials=env.nworld,
    duration_s=steps * env.policy_dt,
    command=cmd,  # type: ignore[arg-type]
    metrics={m.name: float(v) / n for m, v in zip(env.task.metrics, metric_sums.tolist())},
    falls=float(fell.float().mean()),
    hard_violation_rate=float(hard_sum) / n,
    soft_violation_rate=float(soft_sum) / n,
    violation_rate={k: float(v) / n for k, v in per_term.items()},
    mean_episode_s=float(lengths.mean()) * env.policy_dt,
    wall_s=time.perf_counter() - t0,
  )


def env_and_policy_from_checkpoint(
  checkpoint: str,
  nworld: int | Callable[[object], int],
  device: str | None = None,
  seed: int = 1,
  command: tuple[float, float, float] | None = None,
  episode_length_s: float | None = None,
  resample_s: float | None = None,
  edit: Callable[[object], object] | None = None,
  task: str | None = None,
  task_options: str = "",
  symmetrize: bool = False,
):
  """Rebuild the checkpoint's task and env (nworld worlds, or nworld(task) once the task is built;
  unstaggered clocks) and load its policy; `edit(config)` returns the task config to build instead
  of the stored one (an evaluation's other box size, say). `task_options` (with_task_options) are
  applied last: a variant of the task the policy was trained on (finer terrain, less friction).

  With `command`, a task whose config is FixableCommands (the velocity tasks) tracks that fixed
  (v_x, v_y, w_z) instead of sampling commands; `resample_s` overrides their resampling period.
  With `task` (another registered task's name), that task with its default options is built
  instead and gets the checkpoint's actor, when policy_interface says the policy fits it (a g1-flat
  policy on g1-rough's terrain, say); the critic, which an evaluation does not use, is left out.
  With `symmetrize`, the actor acts mirror-symmetrised (symmetry.Symmetrised; a ValueError naming
  --symmetrize for a task without a mirror).
  """
  from catwarp.tasks import task_entry

  payload = load_checkpoint(checkpoint)
  cfg = payload["config"]
  try:
    entry = task_entry(payload["task"])
  except ValueError as e:
    raise CheckpointError(f"checkpoint {checkpoint}: {e}") from None
  other = task is not None and task != payload["task"]
  try:  # a config of another catwarp version: one line saying which field does not fit
    task_cfg = entry.config_from_dict(cfg)
    if other:
      own, entry = entry.build(task_cfg), task_entry(task)
      task_cfg = entry.config()
    if isinstance(task_cfg, FixableCommands):  # a task without commands ignores `command`
      task_cfg = task_cfg.with_fixed_command(command, resample_s)
    if edit is not None:
      task_cfg = edit(task_cfg)
    task_cfg = with_task_options(task_cfg, task_options)
    env_cfg = EnvConfig(**{**cfg.get("env", {}), "nworld": 1, "device": device, "seed": seed})
    cat = CaTConfig(**cfg.get("cat", {}))
  except TypeError as e:
    raise CheckpointError(f"checkpoint {checkpoint}: its config does not fit this catwarp ({e})") from None
  entry.validate(task_cfg)
  built = entry.build(task_cfg)
  misfit = interface_mismatch(own, env_cfg.decimation, built, env_cfg.decimation) if other else None
  if misfit:
    key, value, ours = misfit
    raise CheckpointError(
      f"--task {built.name}: a {own.name} policy does not fit it ({key}: {value} in {checkpoint}, {ours} in {built.name})"
    )
  env_cfg.nworld = nworld(built) if callable(nworld) else nworld
  env_cfg.stagger_episodes = False
  if episode_length_s is not None:
    env_cfg.episode_length_s = episode_length_s
  if symmetrize and not isinstance(built, Mirrored):  # before the env is built
    raise ValueError(f"--symmetrize needs a task with a mirror (M_s, M_a); {built.name} has none")
  env = Env(built, env_cfg, cat)
  policy = policy_from_checkpoint(payload, env, checkpoint, actor_only=other)
  if symmetrize:
    policy = Symmetrised(policy, task_mirror(built, env.mjm, env.torch_device, "--symmetrize"))
  return env, policy


def with_task_options(config, options: str):
  """`config` (a task's config) with `options` applied on top: the options of its sections as
  `catwarp train TASK` takes them, in one shell-quoted string ("--terrain.resolution 0.05"). A
  ValueError names --task-options where they do not parse; the task's own checks follow at build."""
  if not options.strip():
    return config
  import shlex

  from catwarp.parsing import parse

  try:
    return parse(type(config), shlex.split(options), prog="--task-options", default=config)
  except ValueError as e:  # a ParseError (one line), or shlex's unbalanced quotes
    raise ValueError(f"--task-options {options!r}: {e}") from None


def policy_interface(task, decimation: int) -> dict:
  """What a policy's weights assume of the task it acts in: its observation blocks (name, size) in
  order, its joints in action order, the action scale and clip, the gait clock and the control
  period (s). Two tasks with equal interfaces can run each other's actors."""
  description, layout = getattr(task, "description", None), getattr(task, "obs_layout", None)
  return {
    "observation blocks": [(t.name, t.size) for t in layout.terms] if layout is not None else task.num_obs,
    "action joints": list(getattr(task, "joints", ())) or task.num_actions,
    "action scale and clip": (getattr(task, "action_scale", None), getattr(task, "action_clip", None)),
    "gait period and phase offsets": (
      getattr(getattr(task, "cfg", None), "gait_period_s", None),
      tuple(description.gait_phase_offsets) if description is not None else None,
    ),
    "control period": round(float(task.build_model().opt.timestep) * decimation, 9),
  }


def interface_mismatch(theirs_task, theirs_decimation: int, ours_task, ours_decimation: int):
  """The first entry of policy_interface in which a policy of `theirs_task` (stepped at
  `theirs_decimation`) does not fit `ours_task`, as (key, their value, our value); None where it fits."""
  theirs, ours = policy_interface(theirs_task, theirs_decimation), policy_interface(ours_task, ours_decimation)
  return next(((k, v, ours[k]) for k, v in theirs.items() if ours[k] != v), None)


ACTOR_KEYS = ("actor.", "log_std", "obs_norm.")
"""State-dict entries of an ActorCritic that the actor uses (the critic and its normaliser do not)."""


def policy_from_checkpoint(payload: dict, env: Env, source: str, actor_only: bool = False):
  """The policy of a loaded checkpoint `payload` in eval mode, for `env` (checked to fit),
  with the PPO settings of runs made under older option names mapped to today's. `actor_only`:
  the checkpoint is of another task whose actor fits env's (policy_interface); only the actor's
  weights and normaliser are loaded."""
  if actor_only:
    payload = {**payload, "policy": {k: v for k, v in payload["policy"].items() if k.startswith(ACTOR_KEYS)}}
  check_fits(payload, env, source, actor_only)
  try:
    ppo_cfg = PPOConfig(**ppo_fields(payload.get("config", {}).get("ppo", {})))
  except TypeError as e:
    raise CheckpointError(f"checkpoint {source}: its config does not fit this catwarp ({e})") from None
  ppo_cfg.validate()
  policy = make_policy(env, ppo_cfg)
  try:
    loaded = policy.load_state_dict(payload["policy"], strict=not actor_only)
    lacking = [k for k in loaded.missing_keys if k.startswith(ACTOR_KEYS)] + list(loaded.unexpected_keys)
    if lacking:  # actor_only: every actor entry must come from the checkpoint
      raise RuntimeError(f"Error(s) in loading state_dict: missing or unexpected {', '.join(lacking)}")
  except (RuntimeError, KeyError) as e:  # missing, unexpected or misshapen tensors
    lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()][:2]  # the heading and the first misfit
    raise CheckpointError(f"checkpoint {source}: its policy does not fit the network ({' '.join(lines)})") from None
  policy.eval()
  return policy


def evaluate_checkpoint(
  checkpoint: str,
  trials: int = 250,
  duration_s: float = 20.0,
  command: tuple[float, float, float] = (0.6, 0.0, 0.0),
  device: str | None = None,
  seed: int = 1,
  record: str | None = None,
  record_worlds: int = 4,
  task: str | None = None,
  task_options: str = "",
  symmetrize: bool = False,
) -> EvalResult:
  """The paper's protocol on `checkpoint` (on `task` instead of its own: env_and_policy_from_checkpoint);
  with `record`, the first `record_worlds` trials are also saved as a recording (catwarp/recording.py)
  at that path; with `symmetrize`, the actor mirror-symmetrised."""
  # the protocol's trials end at duration_s, not by a time-out
  env, policy = env_and_policy_from_checkpoint(
    checkpoint, trials, device, seed, command, duration_s + 1.0, task=task, task_options=task_options,
    symmetrize=symmetrize,
  )  # fmt: skip
  steps = int(round(duration_s / env.policy_dt))
  if steps < 1:
    raise ValueError(f"--duration-s {duration_s} is shorter than one policy step ({env.policy_dt} s)")
  recorder = None
  if record is not None:
    from catwarp.recording import recorder_for

    recorder = recorder_for(env, record_worlds, {"checkpoint": str(checkpoint), "command": list(command)})
    recorder.capture()  # the reset state, before the first step
  result = evaluate_policy(env, policy, steps, recorder.capture if recorder is not None else None)
  if recorder is not None:
    recorder.recording().save(record)
  return result
