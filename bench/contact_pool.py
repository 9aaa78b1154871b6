"""How much of MuJoCo-Warp's contact pool and constraint rows a task's worlds use at most: the sizes
`--env.nconmax` and `--env.njmax` must hold, measured rather than guessed.

  python bench/contact_pool.py --task g1-rough --nworld 128 --steps 400 --out bench/results/contact_pool.json
  python bench/contact_pool.py --task g1-rough --checkpoint tests/data/g1_flat_walking/model.pt \\
      --task-options="--curriculum.max-init-level 9"

Steps the task's worlds under each drive in turn (`--drives`): `policy` (the deterministic actions
of `--checkpoint`'s actor, which may be another task's, as `catwarp eval --task` runs it; skipped
without one), `normal_S` (N(0, S) actions: a flailing, falling robot). Worlds fall and reset as in
training. After every step it reads each world's constraint rows (d.nefc: the rows it asked for,
which MuJoCo-Warp counts past njmax too) and its contacts (the pool's worldid), and the pool's total.

Writes OUT (JSON: device, versions, task, nworld, the pool's sizes, and per drive: the most rows and
contacts any world held at one step, the 99th percentile over worlds of each world's most, the
median, the pool's most in use, the world-steps that overflowed, those whose solver ran out of
iterations (`solver_limit_world_steps`, of `world_steps`), the falls, and `touching`: for each body
whose colliders touched anything, the share of world-steps in which they did).

MuJoCo-Warp runs many of its solver kernels with a thread for every row of every world, used or
not, so an oversized njmax costs time; an undersized one ends the worlds that overflow like falls
(catwarp counts them; training stops past --run.max-overflow-fraction).
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from common import environment_facts, write_json  # noqa: E402


def drive_names(s: str) -> str:
  if s != "policy" and not (s.startswith("normal_") and _positive(s[7:])):
    raise argparse.ArgumentTypeError(f"{s!r}: a drive is policy or normal_S with S > 0 (e.g. normal_0.8)")
  return s


def _positive(x: str) -> bool:
  try:
    return float(x) > 0
  except ValueError:
    return False


def measure(env, act, steps: int) -> dict:
  """Step `env` `steps` times with act() setting the actions first: the most rows (nefc) and
  contacts any world held, the spread of each world's most, and the pool's most in use."""
  import numpy as np

  from catwarp.kernels.mdp import Stat

  d, n = env.d, env.nworld
  rows_max, contacts_max, pool_max = np.zeros(n, np.int64), np.zeros(n, np.int64), 0
  geom_body = env.mjm.geom_bodyid
  touching = np.zeros(env.mjm.nbody, np.int64)  # world-steps in which a body's colliders touch anything
  t0 = time.perf_counter()
  for _ in range(steps):
    act()
    env.step()
    nacon = int(d.nacon.numpy()[0])
    world = d.contact.worldid.numpy()[:nacon]
    per_world = np.bincount(world, minlength=n)[:n]
    rows_max = np.maximum(rows_max, d.nefc.numpy()[:n])
    contacts_max = np.maximum(contacts_max, per_world)
    pool_max = max(pool_max, nacon)
    bodies = geom_body[d.contact.geom.numpy()[:nacon]]  # (nacon, 2)
    pairs = np.unique(np.concatenate([world * env.mjm.nbody + bodies[:, 0], world * env.mjm.nbody + bodies[:, 1]]))
    np.add.at(touching, pairs % env.mjm.nbody, 1)
  stats, _ = env.pop_stats()  # summed over the drive's world-steps
  names = [env.mjm.body(b).name for b in range(env.mjm.nbody)]
  return {
    "steps": steps,
    "rows_max": int(rows_max.max()),
    "rows_p99_world": float(np.percentile(rows_max, 99)),
    "rows_median_world": float(np.median(rows_max)),
    "contacts_max_world": int(contacts_max.max()),
    "contacts_p99_world": float(np.percentile(contacts_max, 99)),
    "pool_max": pool_max,
    "overflow_world_steps": int(stats[Stat.OVERFLOW_WORLDS]),
    # world-steps whose Newton solver or line search ran out of iterations in a substep, and falls
    "solver_limit_world_steps": int(stats[Stat.SOLVER_LIMIT]),
    "world_steps": int(stats[Stat.STEPS]),
    "falls": int(stats[Stat.FALLS]),
    "touching": {names[b]: float(touching[b] / (steps * n)) for b in np.flatnonzero(touching) if b != 0},
    "wall_s": time.perf_counter() - t0,
  }


def main(argv: list[str] | None = None) -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--task", default="g1-rough")
  p.add_argument("--task-options", default="", help="the task's own options, as catwarp train takes them")
  p.add_argument("--checkpoint", default=None, help="a policy whose actor fits the task (the policy drive)")
  p.add_argument("--nworld", type=int, default=64)
  p.add_argument("--steps", type=int, default=400, help="policy steps a drive")
  p.add_argument("--drives", nargs="+", type=drive_names, default=["policy", "normal_0.8", "normal_1.5"])
  p.add_argument("--nconmax", type=int, default=None, help="contacts a world in the pool (None: the task's)")
  p.add_argument("--njmax", type=int, default=None, help="constraint rows a world (None: the task's)")
  p.add_argument("--seed", type=int, default=7)
  p.add_argument("--device", default=None)
  p.add_argument("--out", default="runs/bench/contact_pool.json")
  a = p.parse_args(argv)
  for name in ("nworld", "steps", "nconmax", "njmax"):
    v = getattr(a, name)
    if v is not None and v < 1:
      p.error(f"--{name.replace('_', '-')} must be >= 1, got {v}")
  if a.checkpoint is not None and not pathlib.Path(a.checkpoint).exists():
    p.error(f"--checkpoint {a.checkpoint} does not exist")
  if a.checkpoint is not None and (a.nconmax or a.njmax):
    p.error("--nconmax and --njmax apply without --checkpoint (a checkpoint's env is built with its task's pool)")

  import torch

  from catwarp.checkpoints import CheckpointError
  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.evaluate import env_and_policy_from_checkpoint, with_task_options
  from catwarp.tasks import make_task, task_entry

  pool = {"nconmax": a.nconmax, "njmax": a.njmax}
  try:
    if a.checkpoint is not None:
      env, policy = env_and_policy_from_checkpoint(
        a.checkpoint, a.nworld, device=a.device, seed=a.seed, task=a.task, task_options=a.task_options
      )
    else:
      config = with_task_options(task_entry(a.task).config(), a.task_options)
      env = Env(make_task(a.task, config), EnvConfig(nworld=a.nworld, device=a.device, seed=a.seed, **pool))
      policy = None
  except (CheckpointError, ValueError) as e:
    print(f"contact_pool: error: {e}", file=sys.stderr)
    return 2
  torch.manual_seed(a.seed)  # the normal_S drives' actions
  obs, actions = env.view("obs"), env.view("actions")
  drives = {}
  for name in a.drives:
    if name == "policy":
      if policy is None:
        continue

      def act():
        with torch.no_grad():
          actions.copy_(policy.mu(obs))
    else:
      sigma = float(name[7:])

      def act(sigma=sigma):
        actions.normal_(0.0, sigma)

    env.reset()
    drives[name] = measure(env, act, a.steps)
    print(name, drives[name], flush=True)
  payload = {
    **environment_facts(),
    "task": a.task,
    "task_options": a.task_options,
    "checkpoint": a.checkpoint,
    "nworld": a.nworld,
    "seed": a.seed,
    "nconmax": int(env.d.naconmax) // a.nworld,
    "njmax": int(env.d.njmax),
    "drives": drives,
  }
  write_json(pathlib.Path(a.out), payload)
  print(f"wrote {a.out}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
