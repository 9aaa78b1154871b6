"""Typed configuration. Every field is documented; the CLI is generated from these dataclasses.

Each config's validate() refuses values that would train nonsense, in one line that names the CLI
option (`--ppo.clip must be > 0, got -0.1`); every float, and every float in a tuple, must be finite.
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Literal

INT32_MAX = 2**31 - 1


def option(section: str, field: str) -> str:
  """The CLI option of a config field: ('velocity', 'command_lo') -> '--velocity.command-lo'."""
  return f"--{section.replace('_', '-')}.{field.replace('_', '-')}"


def require(ok: bool, section: str, field: str, rule: str, value) -> None:
  """ValueError naming the option unless `ok`."""
  if not ok:
    raise ValueError(f"{option(section, field)} {rule}, got {value!r}")


def writable_file(path, flag: str):
  """`path` (a pathlib.Path) checked before any work: it names a file, not a folder, in a folder
  that can be made and written; else a ValueError naming the CLI option `flag`. The folders the check
  makes are removed again, so that a command refused later leaves nothing behind; whoever writes the
  file makes them (write_json, the checkpoint and recording writers, export)."""
  import os

  if path.is_dir():
    raise ValueError(f"{flag} {path} is a folder; name a file")
  made = [p for p in (path.parent, *path.parent.parents) if not p.exists()]  # deepest first
  try:
    path.parent.mkdir(parents=True, exist_ok=True)
    probe = path.parent / f".{path.name}.probe{os.getpid()}"
    probe.write_text("")
    probe.unlink()
  except OSError as e:
    raise ValueError(f"{flag} {path}: cannot write there ({e.strerror or e})") from None
  finally:
    for folder in made:
      try:
        folder.rmdir()
      except OSError:  # another process wrote into it meanwhile: it stays
        break
  return path


def require_finite(cfg, section: str) -> None:
  """Every float field of the dataclass `cfg` (and every float of a tuple field) is finite."""
  for f in dataclasses.fields(cfg):
    v = getattr(cfg, f.name)
    values = v if isinstance(v, tuple) else (v,)
    for x in values:
      if isinstance(x, float) and not math.isfinite(x):
        raise ValueError(f"{option(section, f.name)} must be finite, got {v!r}")


Broadphase = Literal["auto", "nxn", "sap_tile", "sap_segmented"]
"""MuJoCo-Warp's broadphase as --env.broadphase names it (EnvConfig.broadphase)."""


@dataclasses.dataclass
class EnvConfig:
  """Parallel MuJoCo-Warp worlds and the policy clock."""

  nworld: int = 4096
  """Number of parallel worlds (environments)."""
  decimation: int = 4
  """Physics steps per policy step: 4 x 0.005 s gives a 50 Hz policy."""
  episode_length_s: float = 20.0
  """Time-out of an episode, in seconds (time-outs are bootstrapped)."""
  seed: int = 0
  """Seed of the kernels' random numbers (resets, commands)."""
  nconmax: int | None = None
  """Contacts per world to allocate (pool of nconmax * nworld); None takes the task's default."""
  njmax: int | None = None
  """Constraint rows per world; None takes the task's default."""
  stagger_episodes: bool = True
  """Start the episode clocks at random times so that time-outs are spread out (off for evaluation)."""
  graph: bool = True
  """Capture the whole env step as one graph (CUDA graph on a GPU, Warp's CPU graph on the CPU)."""
  device: str | None = None
  """Warp/torch device, e.g. 'cuda:0' or 'cpu'; None picks CUDA when present."""
  broadphase: Broadphase = "auto"
  """MuJoCo-Warp's broadphase: `auto` keeps the one put_model picks (nxn below 250k candidate geom
  pairs, as for every task here); `sap_tile` and `sap_segmented` sort the geoms' extents instead of
  testing every candidate pair: 1,718 a world on g1-rough (2,902 with the G1's arm colliders), 55 on
  g1-flat."""
  compile_workers: int = 0
  """Threads that compile the task's static Warp modules (its `warp_modules`) in parallel before the
  first step, on a cold kernel cache; 0 compiles every module at its first use, one after another
  (bench/cold_start.py measures the difference)."""

  def validate(self) -> None:
    require_finite(self, "env")
    require(self.nworld >= 1, "env", "nworld", "must be >= 1", self.nworld)
    require(self.decimation >= 1, "env", "decimation", "must be >= 1", self.decimation)
    # the episode clock is an int32 of policy steps: 1e5 s keeps it in range down to 0.1 ms steps
    require(
      0 < self.episode_length_s <= 1e5, "env", "episode_length_s", "must lie in (0, 1e5] s", self.episode_length_s
    )
    require(0 <= self.seed <= INT32_MAX, "env", "seed", f"must lie in [0, {INT32_MAX}]", self.seed)
    for name in ("nconmax", "njmax"):
      v = getattr(self, name)
      require(v is None or v >= 1, "env", name, "must be >= 1", v)
    require(0 <= self.compile_workers <= 256, "env", "compile_workers", "must lie in [0, 256]", self.compile_workers)
    require(valid_device(self.device), "env", "device", "must be cpu, cuda or cuda:N", self.device)


def valid_device(device: str | None) -> bool:
  """None (CUDA when present), 'cpu', 'cuda' or 'cuda:N'."""
  return device is None or bool(re.fullmatch(r"cpu|cuda(:\d+)?", device))


@dataclasses.dataclass
class CaTConfig:
  """Constraints as Terminations (Eq. 3) and its curricula."""

  tau: float = 0.95
  """Decay of the c_max moving average of the batch maximum violation."""
  soft_p_max_start: float = 0.05
  """p_max of soft constraints at the start of training."""
  soft_p_max_end: float = 0.25
  """p_max of soft constraints at the end of training (interpolated in 1/p, the expected time to termination)."""
  late_start: float = 0.2
  """Training progress at which the clearance and tilt constraints start to ramp in."""
  late_end: float = 0.7
  """Training progress at which they are fully enabled (and h_apex_min reaches its final value)."""

  def validate(self) -> None:
    require_finite(self, "cat")
    require(0.0 <= self.tau < 1.0, "cat", "tau", "must lie in [0, 1)", self.tau)
    for name in ("soft_p_max_start", "soft_p_max_end"):
      require(0.0 < getattr(self, name) <= 1.0, "cat", name, "must lie in (0, 1]", getattr(self, name))
    require(
      0.0 <= self.late_start < self.late_end <= 1.0, "cat", "late_start",
      "must be below --cat.late-end, both in [0, 1]", (self.late_start, self.late_end),
    )  # fmt: skip


@dataclasses.dataclass
class PPOConfig:
  """CaT-PPO hyperparameters (defaults from the CaT authors' code)."""

  horizon: int = 24
  """Policy steps per world per iteration."""
  epochs: int = 5
  """Passes over the rollout per iteration."""
  minibatch_size: int = 16384
  """Samples per gradient step."""
  lr: float = 3e-4
  """Adam learning rate: the constant one with lr_schedule 'fixed', the starting one otherwise."""
  lr_schedule: Literal["fixed", "adaptive", "linear"] = "adaptive"
  """'adaptive' follows the KL divergence once per update (Eq. 7 on the update's mean KL: lr / 1.5
  above 2 x desired_kl, x 1.5 below half of it, within [1e-5, 1e-2]); 'fixed' keeps lr (the paper's
  baseline); 'linear' anneals it to 0 over the run. Adaptive is the default: as the learned action
  std shrinks, fixed-size Adam steps move the policy ever further per update until one diverges
  (bench/README.md, "Learning-rate schedule")."""
  desired_kl: float = 0.01
  """KL threshold of the adaptive schedule."""
  gamma: float = 0.99
  """Discount factor."""
  lam: float = 0.95
  """GAE lambda."""
  clip: float = 0.2
  """PPO ratio clip epsilon."""
  value_clip: float | None = None
  """Clip the value loss around the old values (Eq. 8-9) with this epsilon; None disables it."""
  entropy_coef: float = 0.001
  """Entropy bonus coefficient."""
  value_coef: float = 2.0
  """Critic loss coefficient."""
  max_grad_norm: float | None = 1.0
  """Clip the global gradient norm; None disables it."""
  init_std: float = 1.0
  """Initial action standard deviation (state independent, learned)."""
  actor_hidden: tuple[int, ...] = (512, 256, 128)
  """Actor MLP hidden sizes (ELU)."""
  critic_hidden: tuple[int, ...] = (512, 256, 128)
  """Critic MLP hidden sizes (ELU)."""
  normalize_obs: bool = True
  """Running mean/std normalisation of observations (actor and critic)."""
  reward_clip_min: float | None = 0.0
  """Clip rewards from below (the CaT code keeps r >= 0); None disables it."""
  symmetry_coef: float = 0.0
  """beta of the symmetry loss (paper Eq. 5-6): L = L_PPO + beta E||mu(s) - M_a(mu(M_s(s)))||, s and
  a mirrored about the robot's sagittal plane (catwarp/symmetry.py); 0 leaves it out. Keep it small
  (0.1): at 1.0 g1-rough collapsed from scratch (docs/training.md, "The symmetry loss")."""
  critic_warmup_iterations: int = 0
  """The run's first N iterations update only the critic: the actor and its std keep their weights
  (their gradients are zeroed) and the adaptive lr holds. For --run.init-actor: a fresh critic first
  learns the loaded actor's values; without it the actor's first updates follow the advantages of a
  random value function."""

  def validate(self) -> None:
    require_finite(self, "ppo")
    require(
      self.critic_warmup_iterations >= 0,
      "ppo",
      "critic_warmup_iterations",
      "must be >= 0",
      self.critic_warmup_iterations,
    )
    for name in ("horizon", "epochs", "minibatch_size"):
      require(getattr(self, name) >= 1, "ppo", name, "must be >= 1", getattr(self, name))
    require(0.0 < self.gamma <= 1.0, "ppo", "gamma", "must lie in (0, 1]", self.gamma)
    require(0.0 <= self.lam <= 1.0, "ppo", "lam", "must lie in [0, 1]", self.lam)
    for name in ("lr", "desired_kl", "clip", "value_coef", "init_std"):
      require(getattr(self, name) > 0, "ppo", name, "must be > 0", getattr(self, name))
    require(self.entropy_coef >= 0, "ppo", "entropy_coef", "must be >= 0", self.entropy_coef)
    require(self.symmetry_coef >= 0, "ppo", "symmetry_coef", "must be >= 0", self.symmetry_coef)
    for name in ("value_clip", "max_grad_norm"):
      v = getattr(self, name)
      require(v is None or v > 0, "ppo", name, "must be > 0 (or None)", v)
    for name in ("actor_hidden", "critic_hidden"):
      v = getattr(self, name)
      require(all(h >= 1 for h in v), "ppo", name, "must be layer widths >= 1", v)


# what --accel.compile-parts can name, in the order of its default (all of them)
COMPILE_PARTS = ("loss", "gae", "adam", "rollout")


@dataclasses.dataclass
class AccelConfig:
  """How the update and the rollout run on the device. Compilation, CUDA graphs, fused Adam and
  aligned inputs do the same maths as the plain eager path (the tests check each against it); bf16
  and tf32 trade float precision for speed. bench/README.md has what each one gains."""

  compile: Literal["auto", "on", "off"] = "auto"
  """torch.compile the minibatch loss, the CaT-GAE loop, Adam's step (CUDA only) and the rollout's
  policy half-step. 'auto' compiles on CUDA and runs eagerly on the CPU; compiling takes about 20 s
  at the first collect and update."""
  compile_parts: tuple[Literal["loss", "gae", "adam", "rollout"], ...] = COMPILE_PARTS
  """What `compile` compiles: the minibatch loss (forward and backward), the CaT-GAE loop, Adam's
  step (CUDA only; left out, Adam runs as the fused kernel) and the rollout's policy half-step.
  Each part costs Dynamo's trace in every process's first iterations, warm caches or not (Adam's
  step about 3 s on 2 CPU cores), against a few fused kernels per iteration."""
  cuda_graph_update: bool = True
  """On CUDA, capture the whole PPO update as one CUDA graph and replay it every iteration."""
  cuda_graph_rollout: bool = True
  """On CUDA, capture the rollout's policy and storage half-steps as CUDA graphs (2 x horizon + 1
  graphs in one pool; with several ranks the normaliser reductions stay outside them)."""
  fused_adam: bool = True
  """On CUDA, Adam as torch's fused kernel instead of its foreach kernels, where Adam's step is not
  compiled."""
  bf16: bool = False
  """Run the update's network passes under bfloat16 autocast; parameters, Adam, log-probabilities
  and losses stay float32. Off by default: it trades precision of the probability ratio for speed,
  and no policy has been trained with it yet."""
  tf32: bool = True
  """On CUDA, let float32 matrix products use TF32 tensor cores (about 1e-3 relative error). Off
  gives full float32, as the GPU tests that compare batched against per-step passes need."""
  align_inputs: bool = True
  """Zero-pad the update's network inputs (and the first layers' weights, inside the pass) to a
  multiple of 8 columns, so that cuBLAS takes its aligned kernels; the same maths."""

  def compiles(self, device) -> bool:
    """Whether torch.compile is used on `device` (a torch.device or its name), for some part."""
    on = self.compile == "on" or (self.compile == "auto" and str(device).startswith("cuda"))
    return on and len(self.compile_parts) > 0

  def compiles_part(self, part: str, device) -> bool:
    """Whether torch.compile is used on `device` for `part` (one of COMPILE_PARTS)."""
    return self.compiles(device) and part in self.compile_parts

  @property
  def cuda_graphs(self) -> bool:
    """Whether any CUDA graph is asked for."""
    return self.cuda_graph_update or self.cuda_graph_rollout

  def validate(self) -> None:
    require(self.compile in ("auto", "on", "off"), "accel", "compile", "must be 'auto', 'on' or 'off'", self.compile)
    parts = tuple(self.compile_parts)
    require(
      all(p in COMPILE_PARTS for p in parts) and len(set(parts)) == len(parts),
      "accel", "compile_parts", f"must be distinct names among {', '.join(COMPILE_PARTS)}", " ".join(map(str, parts)),
    )  # fmt: skip


ACCEL_FIELDS = tuple(f.name for f in dataclasses.fields(AccelConfig))


def ppo_fields(stored: dict) -> dict:
  """PPOConfig fields of a stored ppo section (a checkpoint's config): runs made before the accel
  section held its switches here (and, older still, cuda_graphs and a boolean compile); those are
  left for accel_fields."""
  return {
    k: tuple(v) if isinstance(v, list) else v for k, v in stored.items() if k not in ACCEL_FIELDS + ("cuda_graphs",)
  }


def accel_fields(config: dict) -> dict:
  """AccelConfig fields of a stored run config: its accel section, else the switches that older runs
  kept in their ppo section (cuda_graphs split into the update's and the rollout's, a boolean
  compile made auto / on / off)."""
  if "accel" in config:
    return dict(config["accel"])
  ppo = config.get("ppo", {})
  accel = {k: ppo[k] for k in ACCEL_FIELDS if k in ppo}
  if "cuda_graphs" in ppo:
    accel.setdefault("cuda_graph_update", ppo["cuda_graphs"])
    accel.setdefault("cuda_graph_rollout", ppo["cuda_graphs"])
  if isinstance(accel.get("compile"), bool):
    accel["compile"] = "on" if accel["compile"] else "off"
  return accel


@dataclasses.dataclass
class RunConfig:
  """Training loop, logging and checkpoints."""

  max_iterations: int = 1500
  """PPO iterations; curricula progress with iteration / max_iterations."""
  max_time_s: float | None = None
  """Stop after this much training wall time; curricula then progress with the larger of both fractions.
  The first two iterations of a process (compilation and graph capture) are not counted (warmup_s)."""
  log_dir: str = "runs"
  """Folder for TensorBoard logs, checkpoints and the run's config."""
  run_name: str | None = None
  """Sub-folder of log_dir; None makes one from the task and the time."""
  save_interval: int = 100
  """Iterations between checkpoints (the last iteration is always saved)."""
  progress_floor: float = 0.0
  """Training progress never drops below this (in [0, 1]). Progress drives CaT's soft p_max and late
  constraints, the task's curricula and gates (--box.variety-from) and the linear lr schedule. 1.0
  holds them all at their end: a finished run resumed with a larger budget then trains on as it
  ended (without it, the larger budget moves progress back), as does a --run.init-actor run of the
  source's own task."""
  resume: str | None = None
  """Checkpoint to continue from (a .pt file, or a run folder holding model.pt)."""
  init_actor: str | None = None
  """Start a new run with the actor of this checkpoint (a .pt file or run folder): its weights,
  action std and observation normaliser, from a run of this task or of another whose actor fits this
  one's (the same observation blocks, joints, action scale, gait clock and control period: a g1-flat
  walker for g1-rough). The critic, the optimiser, c_max and the curricula start fresh, at iteration
  0; see --ppo.critic-warmup-iterations. A resume keeps the run's own actor."""
  init_actor_lr: bool = True
  """With --run.init-actor and the adaptive lr schedule, the actor's first update takes the source
  run's last lr (the step size its updates had adapted to the loaded actor's std; a walker's std is
  far below --ppo.init-std, and --ppo.lr's steps would move it by many times the KL the schedule
  aims at); a critic warm-up before it runs at --ppo.lr. --run.no-init-actor-lr keeps --ppo.lr."""
  overwrite: bool = False
  """Train into a run folder that already holds a run, replacing its checkpoint and config (without
  it such a folder is refused; a folder another training is writing to is always refused)."""
  console: bool = True
  """Print a live progress line."""
  max_nan_fraction: float = 0.01
  """Abort when more than this fraction of world-steps in an iteration had a non-finite state."""
  max_overflow_fraction: float = 0.001
  """Abort when more than this fraction of world-steps in an iteration overflowed the contact or
  constraint buffers (those worlds are reset; a larger share means the buffers are too small)."""

  def validate(self) -> None:
    require_finite(self, "run")
    require(self.max_iterations >= 1, "run", "max_iterations", "must be >= 1", self.max_iterations)
    require(self.max_time_s is None or self.max_time_s > 0, "run", "max_time_s", "must be > 0", self.max_time_s)
    require(self.save_interval >= 1, "run", "save_interval", "must be >= 1", self.save_interval)
    require(0.0 <= self.progress_floor <= 1.0, "run", "progress_floor", "must lie in [0, 1]", self.progress_floor)
    for name in ("max_nan_fraction", "max_overflow_fraction"):
      require(0.0 <= getattr(self, name) <= 1.0, "run", name, "must lie in [0, 1]", getattr(self, name))
