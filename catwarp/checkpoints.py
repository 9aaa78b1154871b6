"""Checkpoint files and run folders: model.pt written atomically, read back with one-line errors,
and the folder a training owns (chosen, checked and locked before any work)."""

from __future__ import annotations

import dataclasses
import os
import pathlib
import time

import torch

from catwarp.config import RunConfig, writable_file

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


class CheckpointError(ValueError):
  pass


def without_optimizer(payload: dict) -> dict:
  """`payload` with Adam's moments left out (`optimizer` None; about half of a checkpoint's bytes):
  the file a results folder keeps. It evaluates, views, exports and warm-starts as the full one does;
  a --run.resume of it goes on with a fresh Adam at the stored learning rate (catwarp.runner)."""
  return {**payload, "optimizer": None}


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


def check_fits(payload: dict, env, source: str, actor_only: bool = False) -> None:
  """Refuses a checkpoint whose task or sizes are not env's (a catwarp.env.Env); `actor_only`: only
  the actor's sizes (a policy of another task, catwarp.evaluate.policy_interface)."""
  t = env.task
  want = {"task": t.name, "num_obs": t.num_obs, "num_critic_obs": t.num_critic_obs, "num_actions": t.num_actions}
  if actor_only:
    want = {k: want[k] for k in ("num_obs", "num_actions")}
  got = {k: payload.get(k) for k in want}
  if got != want:
    raise CheckpointError(f"checkpoint {source} does not fit task {t.name}: it has {got}, the task needs {want}")


def check_network(payload: dict, policy: torch.nn.Module, source: str) -> None:
  """Refuses a checkpoint whose networks have other sizes than `policy`, naming the first tensor
  that differs and the options that size the networks."""
  ours = policy.state_dict()
  theirs = payload.get("policy", {})
  for name, tensor in ours.items():
    other = theirs.get(name)
    if other is not None and tuple(other.shape) != tuple(tensor.shape):
      raise CheckpointError(
        f"checkpoint {source} has other network sizes: {name} is {tuple(other.shape)} there and "
        f"{tuple(tensor.shape)} here (--ppo.actor-hidden, --ppo.critic-hidden must be the run's)"
      )


def read_world_state(source: str, iteration: int, several_ranks: bool) -> tuple[dict | None, str | None]:
  """(state.pt beside the checkpoint `source` if it is of `iteration`, None) or (None, why not)."""
  src = pathlib.Path(source)
  path = (src if src.is_dir() else src.parent) / STATE_FILE
  if several_ranks:
    return None, "several ranks (each rank's worlds are not saved)"
  if not path.is_file():
    return None, f"no {STATE_FILE} beside the checkpoint"
  try:
    state = torch.load(path, map_location="cpu", weights_only=False)
  except Exception as e:  # noqa: BLE001 - a damaged state only costs exactness
    return None, f"{path} cannot be read ({str(e).splitlines()[0][:80]})"
  if state.get("iteration") != iteration:
    return None, f"{path} is of iteration {state.get('iteration')}, the checkpoint of {iteration}"
  return state, None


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
    old = [folder / n for n in ("model.pt", STATE_FILE, "config.json", "run.json")]
    for f in [*old, *folder.glob("events.out.tfevents.*")]:
      f.unlink(missing_ok=True)
  return folder, lock


def kept_in(folder: pathlib.Path) -> str:
  """What a stopped run leaves in `folder`, for its error line."""
  if (folder / "model.pt").is_file():
    return f"last good checkpoint kept in {folder}"
  return f"no checkpoint in {folder}: the run stopped before its first save"


def config_to_dict(**parts) -> dict:
  return {k: dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v for k, v in parts.items()}
