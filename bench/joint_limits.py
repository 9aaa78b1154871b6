"""Where a policy's joints meet their limits: the steps at which each policy joint is past its lower
or upper limit (Table I's hard constraints) or over its torque limit, split by what its foot is doing.

  python bench/joint_limits.py --checkpoint runs/g1-rough-<stamp> --tile stairs_up:5 --out OUT.json

Rolls the checkpoint's deterministic actor at a fixed command (--command, default 0.6 m/s forward) for
--steps policy steps in --nworld worlds, on one tile of a terrain task (--tile KIND:LEVEL) or on the
task's own ground. A joint's foot is the foot body below it in the kinematic tree (the G1's ankle pitch:
the foot of its leg; a joint above both legs has none). At each step past a limit the foot is in
`swing` (none of its contact spheres touching) or in `stance`, and a stance is split by which of its
spheres touch: `front` (ahead of the middle of the foot's spheres, along the foot's x), `back`, or
`both` (a foot bridging a stair's edge touches with one end only). Worlds fall and reset as in
training. --task-options gives a variant of the checkpoint's task (another contact model, say).
Writes OUT (JSON: device, versions, the checkpoint, the tile, the task options, world-steps, the
falls, and per joint: its limits, the least and most angle reached, and the counts).
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from common import environment_facts, write_json  # noqa: E402


def classify(past: np.ndarray, front: np.ndarray, back: np.ndarray) -> dict[str, int]:
  """Counts of the steps where `past` (bool, any shape) holds, by the foot's contact at them: `front`
  and `back` (bool, the same shape) say whether the foot touches with its front or back spheres."""
  stance = past & (front | back)
  return {
    "hits": int(past.sum()),
    "swing": int((past & ~front & ~back).sum()),
    "stance": int(stance.sum()),
    "front": int((stance & front & ~back).sum()),
    "back": int((stance & back & ~front).sum()),
    "both": int((stance & front & back).sum()),
  }


def foot_of(mjm, joint: int, feet: list[int]) -> int | None:
  """The index into `feet` (body ids) of the foot below `joint`'s body in the kinematic tree, or None
  when none or several are (a waist joint)."""
  body = int(mjm.jnt_bodyid[joint])
  below = []
  for i, foot in enumerate(feet):
    b = foot
    while b != 0 and b != body:
      b = int(mjm.body_parentid[b])
    if b == body:
      below.append(i)
  return below[0] if len(below) == 1 else None


def main(argv: list[str] | None = None) -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--checkpoint", required=True)
  p.add_argument("--tile", default=None, metavar="KIND:LEVEL", help="a tile of a terrain task's grid")
  p.add_argument("--command", type=float, nargs=3, default=[0.6, 0.0, 0.0], metavar=("VX", "VY", "WZ"))
  p.add_argument("--nworld", type=int, default=16)
  p.add_argument("--steps", type=int, default=400, help="policy steps")
  p.add_argument("--seed", type=int, default=3)
  p.add_argument(
    "--task-options", default="", help='options applied to the checkpoint\'s task, e.g. "--robot.sole-spheres 5"'
  )
  p.add_argument("--device", default=None)
  p.add_argument("--out", default="runs/bench/joint_limits.json")
  a = p.parse_args(argv)
  if a.nworld < 1 or a.steps < 1:
    p.error("--nworld and --steps must be >= 1")
  if not pathlib.Path(a.checkpoint).exists():
    p.error(f"--checkpoint {a.checkpoint} does not exist")

  import torch

  from catwarp.checkpoints import CheckpointError
  from catwarp.evaluate import env_and_policy_from_checkpoint
  from catwarp.sim2sim import tile_index

  try:
    env, policy = env_and_policy_from_checkpoint(
      a.checkpoint, a.nworld, device=a.device, seed=a.seed, command=tuple(a.command), task_options=a.task_options
    )
  except (CheckpointError, ValueError) as e:
    print(f"joint_limits: error: {e}", file=sys.stderr)
    return 2
  task, mjm, n = env.task, env.mjm, env.nworld
  if a.tile is not None:
    grid = getattr(task, "grid", None)
    if grid is None:
      p.error(f"--tile: the checkpoint's task {task.name} has no terrain grid")
    try:
      level, col = divmod(tile_index(grid, a.tile), grid.ncol)
    except ValueError as e:
      p.error(str(e))
    task.set_tiles(env.io, np.full(n, level), np.full(n, col))
  env.reset()

  jp = task.joint_params
  qadr, actid = jp.qadr.numpy(), jp.actid.numpy()
  lower, upper, tau_lim = jp.q_lower.numpy(), jp.q_upper.numpy(), jp.tau_lim.numpy()
  feet = [mjm.body(b).id for b in task.description.feet]
  geom_foot = task.geom_foot.numpy()  # (ngeom,) the foot index of each foot sphere, -1 elsewhere
  # front or back of each foot sphere: its x in the foot's frame against the middle of the foot's
  x = mjm.geom_pos[:, 0]
  is_front = np.zeros(mjm.ngeom, bool)
  for f in range(len(feet)):
    mine = geom_foot == f
    is_front[mine] = x[mine] > 0.5 * (x[mine].min() + x[mine].max())
  joint_ids = [mjm.joint(name).id for name in task.joints]
  foot = [foot_of(mjm, j, feet) for j in joint_ids]

  obs, actions = env.view("obs"), env.view("actions")
  nj, nf = len(joint_ids), len(feet)
  q_all = np.zeros((a.steps, n, nj), np.float32)
  over = np.zeros((a.steps, n, nj), bool)
  front, back = np.zeros((a.steps, n, nf), bool), np.zeros((a.steps, n, nf), bool)
  for t in range(a.steps):
    with torch.no_grad():
      actions.copy_(policy.mu(obs))
    env.step()
    d = env.d
    q_all[t] = d.qpos.numpy()[:n][:, qadr]
    over[t] = np.abs(d.actuator_force.numpy()[:n][:, actid]) > tau_lim
    nacon = int(d.nacon.numpy()[0])
    geom, world, dist = (
      d.contact.geom.numpy()[:nacon],
      d.contact.worldid.numpy()[:nacon],
      d.contact.dist.numpy()[:nacon],
    )
    for side in (0, 1):
      f = geom_foot[geom[:, side]]
      touch = (f >= 0) & (dist <= 0)
      ends = is_front[geom[:, side]]
      np.logical_or.at(front[t], (world[touch & ends], f[touch & ends]), True)
      np.logical_or.at(back[t], (world[touch & ~ends], f[touch & ~ends]), True)

  from catwarp.kernels.mdp import Stat

  stats, _ = env.pop_stats()  # summed over the rollout's world-steps (and the reset's, which has none)
  falls = int(stats[Stat.FALLS])
  joints = {}
  none = np.zeros((a.steps, n), bool)
  for k, name in enumerate(task.joints):
    fr, bk = (front[:, :, foot[k]], back[:, :, foot[k]]) if foot[k] is not None else (none, none)
    joints[name] = {
      "foot": task.description.feet[foot[k]] if foot[k] is not None else None,
      "lower": float(lower[k]), "upper": float(upper[k]), "torque_limit": float(tau_lim[k]),
      "q_min": float(q_all[:, :, k].min()), "q_max": float(q_all[:, :, k].max()),
      "past_lower": classify(q_all[:, :, k] < lower[k], fr, bk),
      "past_upper": classify(q_all[:, :, k] > upper[k], fr, bk),
      "over_torque": classify(over[:, :, k], fr, bk),
    }  # fmt: skip
  payload = {
    **environment_facts(),
    "checkpoint": a.checkpoint,
    "task": task.name,
    "tile": a.tile,
    "task_options": a.task_options,
    "command": a.command,
    "nworld": n,
    "steps": a.steps,
    "world_steps": n * a.steps,
    "falls": falls,
    "joints": joints,
  }
  write_json(pathlib.Path(a.out), payload)
  for name, r in joints.items():
    if r["past_lower"]["hits"] or r["past_upper"]["hits"] or r["over_torque"]["hits"]:
      print(f"{name}: past lower {r['past_lower']}, past upper {r['past_upper']}, over torque {r['over_torque']}")
  print(f"wrote {a.out}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
