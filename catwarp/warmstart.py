"""`catwarp train TASK --run.init-actor RUN`: a new run whose actor starts as another run's.

The loaded part is the actor (catwarp.evaluate.ACTOR_KEYS): its MLP, the learned log std and the
observation normaliser's running moments. The critic, its normaliser, Adam's state, c_max, the
curricula and the iteration count start fresh. The source run may be of another task when the actor
fits this one's (catwarp.evaluate.policy_interface: the same observation blocks in the same order,
the same joints in action order, action scale and clip, gait clock and control period), which is
how a g1-flat walker starts a g1-rough run. With --ppo.critic-warmup-iterations N the first N
updates train only the critic, so that the actor is not moved by the advantages of a random value
function.
"""

from __future__ import annotations

from catwarp.checkpoints import CheckpointError, check_fits, load_checkpoint
from catwarp.config import EnvConfig

OPTION = "--run.init-actor"


def source_payload(source: str, task, decimation: int, device="cpu") -> dict:
  """The checkpoint at `source`, checked to hold an actor that fits `task` (a built Task) stepped
  at `decimation`; CheckpointError naming --run.init-actor otherwise. Cheap (no env is built), so
  `catwarp train` calls it before the env's compilation."""
  from catwarp.evaluate import interface_mismatch
  from catwarp.tasks import task_entry

  try:
    payload = load_checkpoint(source, device)
  except CheckpointError as e:
    raise CheckpointError(f"{OPTION}: {e}") from None
  try:
    entry = task_entry(payload["task"])
    own = entry.build(entry.config_from_dict(payload["config"]))
    theirs_decimation = int(payload["config"].get("env", {}).get("decimation", EnvConfig().decimation))
  except (ValueError, TypeError) as e:
    raise CheckpointError(f"{OPTION}: checkpoint {source}: {e}") from None
  misfit = interface_mismatch(own, theirs_decimation, task, decimation)
  if misfit:
    key, value, ours = misfit
    raise CheckpointError(
      f"{OPTION}: a {own.name} actor does not fit {task.name} ({key}: {value} in {source}, {ours} in {task.name})"
    )
  return payload


def load_actor(policy, env, source: str) -> dict:
  """Copies the actor of the checkpoint at `source` into `policy` (an ActorCritic for `env`) and
  returns what the run records of it: {"source", "task", "iteration", "lr"} (lr: the source's last
  learning rate)."""
  from catwarp.evaluate import ACTOR_KEYS

  payload = source_payload(source, env.task, env.cfg.decimation, env.torch_device)
  check_fits(payload, env, source, actor_only=True)
  actor = {k: v for k, v in payload["policy"].items() if k.startswith(ACTOR_KEYS)}
  ours = {k: v for k, v in policy.state_dict().items() if k.startswith(ACTOR_KEYS)}
  if set(actor) != set(ours):
    raise CheckpointError(
      f"{OPTION}: the actor of checkpoint {source} and this run's differ in {sorted(set(actor) ^ set(ours))} "
      "(--ppo.normalize-obs must be the source run's)"
    )
  for name, tensor in ours.items():
    if tuple(actor[name].shape) != tuple(tensor.shape):
      raise CheckpointError(
        f"{OPTION}: checkpoint {source} has another actor size: {name} is {tuple(actor[name].shape)} there and "
        f"{tuple(tensor.shape)} here (--ppo.actor-hidden must be the source run's)"
      )
  policy.load_state_dict(actor, strict=False)
  return {
    "source": str(source),
    "task": payload["task"],
    "iteration": int(payload["iteration"]),
    "lr": float(payload["lr"]),
  }
