"""Where MuJoCo-Warp and MuJoCo C part on heightfield terrain: one forward pass of each on the same
walking states, world by world.

  python bench/sim2sim_contacts.py --levels 1 4 --out bench/results/sim2sim_contacts

A policy (default: the g1-flat walker kept for the tests, on g1-rough by `--task`, as `catwarp eval
--task` runs it) walks for --steps policy steps in MuJoCo-Warp on the CPU, --worlds-per-kind worlds
on each terrain kind at each level of --levels (the nominal robot: no pushes, randomisation or
actor noise; the commands cycle through forward, walk-and-turn, sideways and backward). Each world's
state (qpos, qvel, ctrl, qacc_warmstart) is then handed to MuJoCo C (mujoco.mj_forward on the same
host model) and to MuJoCo-Warp's own forward pass, and per world the script records both contact
sets (geoms, distance, position; kept in the JSON where they differ), whether they are the same
(each contact matched to one of the same geom pair within 2 mm), the largest |qacc| difference of
the base and of the joints, and how many contacts of each repeat another one of the same geom pair
within 2 mm (a sphere on the edge between two heightfield prisms gets one contact per prism in
MuJoCo C; MuJoCo-Warp keeps at most 4 per geom pair against a heightfield). Writes OUT/sim2sim_contacts.json and prints a summary
per level: where both find the same contacts, the two accelerations agree to the solver's tolerance;
where they do not, the difference is the contact model's, not the observation's or the policy's.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from common import environment_facts, write_json  # noqa: E402

COMMANDS = np.array([[0.6, 0.0, 0.0], [0.3, 0.0, 0.3], [0.0, 0.3, 0.0], [-0.4, 0.0, 0.0]], np.float32)
"""(4, 3) the commands the worlds cycle through: forward, walk and turn, sideways, backward."""
SAME_POINT_M = 0.002
"""Two contacts of one geom pair closer than this are the same point counted twice."""


def same_point(c: dict, d: dict) -> bool:
  """Two contacts ({"geoms": (g0, g1), "pos": (3,)}) of one geom pair within SAME_POINT_M."""
  return c["geoms"] == d["geoms"] and float(np.linalg.norm(np.subtract(c["pos"], d["pos"]))) < SAME_POINT_M


def repeated(contacts: list[dict]) -> int:
  """How many of `contacts` repeat an earlier one (same_point)."""
  return sum(any(same_point(c, d) for d in contacts[:i]) for i, c in enumerate(contacts))


def same_set(a: list[dict], b: list[dict]) -> bool:
  """Whether two contact lists hold the same contacts: each of one matched to its own one of the
  other of the same geom pair within SAME_POINT_M."""
  if len(a) != len(b):
    return False
  free = list(b)
  for c in a:
    hit = next((d for d in free if same_point(c, d)), None)
    if hit is None:
      return False
    free.remove(hit)
  return True


def compare_level(checkpoint: str, task: str | None, level: int, per_kind: int, steps: int, seed: int) -> dict:
  """Walk, then compare one forward pass world by world (module docstring). Returns the level's
  record: its worlds' rows and a summary."""
  import mujoco
  import mujoco_warp as mjw
  import torch

  from catwarp.evaluate import env_and_policy_from_checkpoint
  from catwarp.sim2sim import nominal

  def nworld(t):  # a task without terrain gets one kind, and is refused below
    grid = getattr(t, "grid", None)
    return per_kind * (grid.ncol if grid is not None else 1)

  env, policy = env_and_policy_from_checkpoint(checkpoint, nworld, "cpu", seed=seed, edit=nominal, task=task)
  t, mjm = env.task, env.mjm
  if getattr(t, "grid", None) is None:
    raise SystemExit(f"--task: {t.name} has no terrain; name a terrain task (g1-rough)")
  if not 0 <= level < t.grid.nrow:
    raise SystemExit(f"--levels: {level} is not a level of {t.name}'s grid (0..{t.grid.nrow - 1})")
  n = env.cfg.nworld
  kinds = np.arange(n) % t.grid.ncol
  t.set_tiles(env.io, np.full(n, level), kinds)
  t.set_commands(env.io, COMMANDS[(np.arange(n) // t.grid.ncol) % len(COMMANDS)])
  env.reset()
  obs = env.view("obs")
  for _ in range(steps):
    with torch.no_grad():
      env.step(policy.mu(obs))
  with env.scoped():
    qpos, qvel, ctrl = env.d.qpos.numpy(), env.d.qvel.numpy(), env.d.ctrl.numpy()
    warm = env.d.qacc_warmstart.numpy()
    mjw.forward(env.m, env.d)
    qacc = env.d.qacc.numpy()
    ncon = int(env.d.nacon.numpy()[0])
    c = env.d.contact
    wid, geom = c.worldid.numpy()[:ncon], c.geom.numpy()[:ncon]
    dist, pos = c.dist.numpy()[:ncon], c.pos.numpy()[:ncon]
  data = mujoco.MjData(mjm)
  rows = []
  for w in range(n):
    data.qpos[:], data.qvel[:], data.ctrl[:], data.qacc_warmstart[:] = qpos[w], qvel[w], ctrl[w], warm[w]
    mujoco.mj_forward(mjm, data)
    mine = [{"geoms": (int(geom[i, 0]), int(geom[i, 1])), "dist": float(dist[i]), "pos": pos[i].tolist()}
            for i in np.nonzero(wid == w)[0]]  # fmt: skip
    theirs = [{"geoms": (int(k.geom[0]), int(k.geom[1])), "dist": float(k.dist), "pos": k.pos.tolist()}
              for k in data.contact[: data.ncon]]  # fmt: skip
    rows.append({
      "world": w, "kind": t.grid.cfg.kinds[kinds[w]], "command": COMMANDS[(w // t.grid.ncol) % len(COMMANDS)].tolist(),
      "contacts_warp": len(mine), "contacts_c": len(theirs), "repeated_c": repeated(theirs),
      "repeated_warp": repeated(mine),
      "same_contacts": same_set(mine, theirs),
      "base_qacc_diff": float(np.abs(qacc[w, :6] - data.qacc[:6]).max()), "base_qacc_max": float(np.abs(data.qacc[:6]).max()),
      "joint_qacc_diff": float(np.abs(qacc[w, 6:] - data.qacc[6:]).max()), "joint_qacc_max": float(np.abs(data.qacc[6:]).max()),
    })  # fmt: skip
    if not rows[-1]["same_contacts"]:  # the two contact sets, by geom name, where they differ
      rows[-1]["warp"] = [{**m, "geoms": [mjm.geom(g).name for g in m["geoms"]]} for m in mine]
      rows[-1]["c"] = [{**m, "geoms": [mjm.geom(g).name for g in m["geoms"]]} for m in theirs]
  same = [r for r in rows if r["same_contacts"]]
  other = [r for r in rows if not r["same_contacts"]]
  summary = {
    "worlds": n,
    "same_contacts": len(same),
    "max_joint_qacc_diff_same": max((r["joint_qacc_diff"] for r in same), default=None),
    "max_base_qacc_diff_same": max((r["base_qacc_diff"] for r in same), default=None),
    "max_joint_qacc_diff_other": max((r["joint_qacc_diff"] for r in other), default=None),
    "max_base_qacc_diff_other": max((r["base_qacc_diff"] for r in other), default=None),
    "c_more_contacts": sum(r["contacts_c"] > r["contacts_warp"] for r in rows),
    "warp_more_contacts": sum(r["contacts_warp"] > r["contacts_c"] for r in rows),
    "other_with_repeated_c": sum(r["repeated_c"] > 0 for r in other),
  }
  return {"level": level, "summary": summary, "worlds": rows}


def _fig(value: float | None, digits: int) -> str:
  """A summary figure, "-" where no world is in its group."""
  return "-" if value is None else f"{value:.{digits}f}"


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--checkpoint", default="tests/data/g1_flat_walking/model.pt")
  p.add_argument("--task", default="g1-rough", help="the terrain task to run the policy on (where it fits)")
  p.add_argument("--levels", type=int, nargs="+", default=[1, 4])
  p.add_argument("--worlds-per-kind", type=int, default=4)
  p.add_argument("--steps", type=int, default=150, help="policy steps walked before the comparison")
  p.add_argument("--seed", type=int, default=1)
  p.add_argument("--out", default="bench/results/sim2sim_contacts")
  args = p.parse_args(argv)
  if args.worlds_per_kind < 1 or args.steps < 1:
    raise SystemExit("--worlds-per-kind and --steps must be >= 1")
  levels = []
  for level in args.levels:
    rec = compare_level(args.checkpoint, args.task, level, args.worlds_per_kind, args.steps, args.seed)
    levels.append(rec)
    s = rec["summary"]
    print(
      f"level {level}: {s['same_contacts']}/{s['worlds']} worlds with the same contacts in both; there the "
      f"largest |qacc| difference is {_fig(s['max_base_qacc_diff_same'], 4)} (base) and {_fig(s['max_joint_qacc_diff_same'], 4)} "
      f"(joints); elsewhere {_fig(s['max_base_qacc_diff_other'], 3)} and {_fig(s['max_joint_qacc_diff_other'], 3)}; "
      f"MuJoCo C has more contacts in {s['c_more_contacts']}, MuJoCo-Warp in {s['warp_more_contacts']}; "
      f"{s['other_with_repeated_c']} of the worlds whose contacts differ have a point MuJoCo C counts twice",
      flush=True,
    )
  out = pathlib.Path(args.out)
  payload = {**environment_facts(), "checkpoint": args.checkpoint, "task": args.task, "steps": args.steps,
             "worlds_per_kind": args.worlds_per_kind, "seed": args.seed, "same_point_m": SAME_POINT_M, "levels": levels}  # fmt: skip
  write_json(out / "sim2sim_contacts.json", payload)
  print(f"wrote {out / 'sim2sim_contacts.json'}")
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
