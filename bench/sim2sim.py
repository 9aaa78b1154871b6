"""The sim-to-sim table: one exported policy in MuJoCo-Warp and in MuJoCo C (as trained, at a finer
timestep, with the robot package's collision meshes at both timesteps, with less friction, with a
heavier base), on the evaluation suite's command grid and push cases, every figure measured the same
way (catwarp.sim2sim.Tracker on the base state); MuJoCo C also reports how long a collider other than
the feet touched anything (`body_contact_s`), the one contact a collider variant can change.

  python bench/sim2sim.py --checkpoint tests/data/g1_flat_walking/model.pt --out bench/results/sim2sim
  python bench/sim2sim.py --checkpoint runs/g1-rough-<stamp> --tile stairs_up:3 --out bench/results/sim2sim_rough
  python bench/sim2sim.py --checkpoint tests/data/g1_flat_walking/model.pt --task g1-rough --tile perlin:2 --out ...

Exports the checkpoint (catwarp/export.py) into OUT, then runs every case for --seconds: MuJoCo-Warp
with one world per case (every robot from the keyframe on heading 0, phase 0, as the MuJoCo C player
starts), MuJoCo C one case after the other. With --tile KIND:LEVEL (a terrain task's policy) every
case runs from that tile's centre, in MuJoCo-Warp on the nominal robot (no training pushes, no
randomisation, no actor noise) and in MuJoCo C on the same tiles, falls judged above the ground.
--task runs the checkpoint's actor on another task where it fits (`catwarp eval --task`): a g1-flat
policy on g1-rough's tiles.
Writes OUT/sim2sim.json and prints a markdown table. With several tiles (--tile perlin:1 stairs_up:4
...), each tile's table goes to OUT/tiles/KIND_LLEVEL.json as it ends, and OUT/sim2sim.json holds
and prints MuJoCo-Warp against MuJoCo C's first --variants row over the tiles: the falls of each,
the mean errors, and the cases that fall in one simulator only.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import time

import numpy as np


def _variants() -> dict:
  from catwarp.sim2sim import Variant

  return {
    "as-trained": Variant(), "1ms": Variant(timestep=0.001), "meshes": Variant(collision="meshes"),
    "meshes-1ms": Variant(timestep=0.001, collision="meshes"), "friction-0.5": Variant(friction_scale=0.5),
    "mass+15%": Variant(base_mass_fraction=0.15),
  }  # fmt: skip


VARIANTS = _variants()
"""MuJoCo C's rows by name (--variants), in the table's order."""


def warp_rows(
  checkpoint: str,
  cases,
  seconds: float,
  push_at_s: float,
  device: str,
  tile: str | None = None,
  task: str | None = None,
) -> list[dict]:
  import torch

  from catwarp.evaluate import env_and_policy_from_checkpoint
  from catwarp.sim2sim import GroundProbe, Tracker, nominal
  from catwarp.tasks.legged import LocomotionConfig

  def start_like_the_player(cfg):  # the player's robot (nominal), from the keyframe on heading 0
    parts = {f.name: dataclasses.replace(v, yaw_range=0.0, joint_noise=0.0) for f in dataclasses.fields(cfg)
             if isinstance(v := getattr(cfg, f.name), LocomotionConfig)}  # fmt: skip
    return dataclasses.replace(nominal(cfg), **parts)

  env, policy = env_and_policy_from_checkpoint(checkpoint, len(cases), device, edit=start_like_the_player,
                                               episode_length_s=seconds + 5.0, task=task)  # fmt: skip
  task = env.task
  commands = np.array([c.command for c in cases], np.float32)
  task.set_commands(env.io, commands)
  env.set_progress(1.0)
  probe = GroundProbe(env.mjm) if tile else None
  if tile:  # every world on the tile, moved to its centre as the player spawns
    from catwarp.sim2sim import tile_index

    t = tile_index(task.grid, tile)
    task.set_tiles(env.io, np.full(len(cases), t // task.grid.ncol), np.full(len(cases), t % task.grid.ncol))
  env.reset()
  with env.scoped():
    if tile:
      centre = task.grid.tile_centres()[t].astype(np.float64)
      qpos, key = env.d.qpos.numpy(), env.mjm.key_qpos[0]
      qpos[:, :2] = centre + key[:2]
      qpos[:, 2] = key[2] + probe.height(*(centre + key[:2]))
      env.d.qpos.assign(qpos)
      task.spawn_origin.assign(np.tile(centre.astype(np.float32), (len(cases), 1)))
    task.phase.zero_()
    task.observe(env.io, only_reset=False)
  loco = task.cfg
  tracker = Tracker(commands.astype(np.float64), loco.fall_height, loco.fall_gravity_z, dt=env.policy_dt)
  obs, done, timeout = env.view("obs"), env.view("done"), env.view("timeout")
  pushes = np.array([c.push for c in cases])
  push_step = int(round(push_at_s / env.policy_dt))
  for k in range(int(round(seconds / env.policy_dt))):
    if k == push_step and pushes.any():
      with env.scoped():
        qvel = env.d.qvel.numpy()
        qvel[:, 1] += pushes
        env.d.qvel.assign(qvel)
    with torch.no_grad():
      env.step(policy.mu(obs))
    with env.scoped():
      qpos = env.d.qpos.numpy()[:, :7].astype(np.float64)
      ground = np.array([probe.height(*q[:2]) for q in qpos]) if tile else 0.0
      fell = (done.cpu().numpy() > 0) & (timeout.cpu().numpy() == 0)  # a fall: its state is already the reset's
      tracker.add(qpos, env.d.qvel.numpy()[:, :6].astype(np.float64), ground, ended=fell)
  return tracker.result()


def mujoco_rows(model, side, variant, cases, seconds: float, push_at_s: float, tile: str | None = None) -> list[dict]:
  from catwarp.sim2sim import MujocoPlayer, OnnxPolicy, play

  player = MujocoPlayer(side, OnnxPolicy(model), variant)
  if tile:
    player.set_tile(tile)
  return [play(player, c.command, seconds, c.push, push_at_s if c.push else None) for c in cases]


def summary(rows, cases) -> dict:
  grid = [r for r, c in zip(rows, cases) if not c.push]
  pushed = [r for r, c in zip(rows, cases) if c.push]
  return {
    "grid_falls": sum(r["fell"] for r in grid), "push_falls": sum(r["fell"] for r in pushed),
    "max_v_xy_error": max(r["v_xy_error"] for r in grid), "max_w_z_error": max(r["w_z_error"] for r in grid),
    "mean_v_xy_error": float(np.mean([r["v_xy_error"] for r in grid])),
    "mean_w_z_error": float(np.mean([r["w_z_error"] for r in grid])),
    "body_contact_s": sum(r["body_contact_s"] for r in rows) if "body_contact_s" in rows[0] else None,
  }  # fmt: skip


def run_tile(args, model, side, cases, tile: str | None) -> list[dict]:
  """Every backend's rows on one tile (None: the task's own ground): [{backend, variant, summary,
  wall_s, cases}], printed as they come."""
  backends = [("MuJoCo-Warp", None)] + [
    (f"MuJoCo C, {VARIANTS[name].label()}", VARIANTS[name]) for name in args.variants
  ]
  results = []
  for name, variant in backends:
    t0 = time.perf_counter()
    if variant is None:
      rows = warp_rows(args.checkpoint, cases, args.seconds, args.push_at_s, args.device, tile, args.task)
    else:
      rows = mujoco_rows(model, side, variant, cases, args.seconds, args.push_at_s, tile)
    results.append({"backend": name, "variant": dataclasses.asdict(variant) if variant else None,
                    "summary": summary(rows, cases), "wall_s": time.perf_counter() - t0,
                    "cases": [{"name": c.name, "push": c.push, **r} for c, r in zip(cases, rows)]})  # fmt: skip
    s = results[-1]["summary"]
    print(f"{tile or ''} {name}: grid falls {s['grid_falls']}, push falls {s['push_falls']}, v_xy err max {s['max_v_xy_error']:.3f} "
          f"mean {s['mean_v_xy_error']:.3f}, w_z err max {s['max_w_z_error']:.3f} mean {s['mean_w_z_error']:.3f}", flush=True)  # fmt: skip
  return results


def print_table(results: list[dict], cases) -> None:
  print(
    "\n| backend | grid falls | push falls (0.3 / 0.6 / 1.0 m/s) | v_xy error mean / max (m/s) | w_z error mean / max (rad/s) "
    "| body contact (s, all cases) |"
  )
  print("|---|---:|---|---|---|---:|")
  for r in results:
    s, pushes = r["summary"], [c for c in r["cases"] if c["push"]]
    fell = " / ".join("fell" if c["fell"] else "ok" for c in pushes)
    contact = "-" if s["body_contact_s"] is None else f"{s['body_contact_s']:.2f}"
    print(f"| {r['backend']} | {s['grid_falls']}/{sum(1 for c in cases if c.grid)} | {fell} | {s['mean_v_xy_error']:.3f} / {s['max_v_xy_error']:.3f} "
          f"| {s['mean_w_z_error']:.3f} / {s['max_w_z_error']:.3f} | {contact} |")  # fmt: skip


def compare(results: list[dict]) -> dict:
  """MuJoCo-Warp (results[0]) against the first MuJoCo C row (results[1]) on one tile: the falls of
  each over every case, the mean errors over the grid, and the cases that fall in one only."""
  warp, c = results[0], results[1]
  return {
    "falls_warp": sum(x["fell"] for x in warp["cases"]), "falls_c": sum(x["fell"] for x in c["cases"]),
    "cases": len(warp["cases"]), "c_backend": c["backend"],
    "mean_v_xy_error": [warp["summary"]["mean_v_xy_error"], c["summary"]["mean_v_xy_error"]],
    "mean_w_z_error": [warp["summary"]["mean_w_z_error"], c["summary"]["mean_w_z_error"]],
    "fall_in_one_only": [a["name"] for a, b in zip(warp["cases"], c["cases"]) if a["fell"] != b["fell"]],
  }  # fmt: skip


def check_tiles(side, tiles: list[str]) -> None:
  """Every tile is KIND:LEVEL of the sidecar's terrain, before the first one runs (SystemExit
  naming --tile otherwise)."""
  if not tiles:
    return
  from types import SimpleNamespace

  from catwarp.sim2sim import tile_index

  terrain = side.raw.get("task_config", {}).get("terrain")
  if not terrain:
    raise SystemExit(f"--tile: the policy's task ({side.raw['task']}) has no terrain")
  kinds = list(terrain["kinds"])  # the grid's shape as tile_index reads it, without building the tiles
  grid = SimpleNamespace(cfg=SimpleNamespace(kinds=kinds), nrow=int(terrain["levels"]), ncol=len(kinds))
  for tile in tiles:
    try:
      tile_index(grid, tile)
    except ValueError as e:
      raise SystemExit(str(e)) from None


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--checkpoint", required=True)
  p.add_argument("--out", default="bench/results/sim2sim")
  p.add_argument("--seconds", type=float, default=10.0)
  p.add_argument("--push-at-s", type=float, default=5.0)
  p.add_argument("--device", default="cpu", help="MuJoCo-Warp's device")
  p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS), help="MuJoCo C's rows")
  p.add_argument("--tile", nargs="+", default=None, metavar="KIND:LEVEL",
                 help="run every case from this tile (a terrain task's policy); several: one table each and "
                      "MuJoCo-Warp against MuJoCo C's first row over them")  # fmt: skip
  p.add_argument("--task", default=None, help="run the policy on this task (its default options) where it fits: "
                 "a g1-flat policy on g1-rough's tiles, say")  # fmt: skip
  args = p.parse_args(argv)
  import mujoco
  import warp as wp

  from catwarp.export import Sidecar, export
  from catwarp.records import write_json
  from catwarp.suite import PUSHES, grid

  out = pathlib.Path(args.out)
  model, side_path = export(args.checkpoint, out, args.task)
  side = Sidecar.load(side_path)
  tiles = args.tile or [None]
  check_tiles(side, args.tile or [])
  commands = side.raw["commands"]
  cases = grid(commands["lo"], commands["hi"]) + PUSHES  # the suite's grid over the policy's command range
  period = side.raw["timing"]["control_period_s"]
  header = {
    "device": args.device, "checkpoint": args.checkpoint,
    "versions": {"mujoco": mujoco.__version__, "warp": wp.__version__}, "seconds": args.seconds,
    "push_at_s": args.push_at_s, "control_period_s": period, "settle_s": 1.0, "task": side.raw["task"],
    "trained_on": side.raw["checkpoint"]["task"],
  }  # fmt: skip
  overview = {}
  for tile in tiles:
    results = run_tile(args, model, side, cases, tile)
    payload = {**header, "date": time.strftime("%Y-%m-%d %H:%M"), "tile": tile, "results": results}
    if len(tiles) == 1:
      write_json(out / "sim2sim.json", payload)
    else:  # one file per tile as it ends, then the overview
      write_json(out / "tiles" / f"{tile.replace(':', '_L')}.json", payload)
      overview[tile] = compare(results)
    print_table(results, cases)
  if len(tiles) > 1:
    write_json(out / "sim2sim.json", {**header, "date": time.strftime("%Y-%m-%d %H:%M"), "tiles": overview})
    print(f"\n| tile | falls MuJoCo-Warp | falls {overview[tiles[0]]['c_backend']} | v_xy error mean W / C (m/s) "
          "| w_z error mean W / C (rad/s) | cases that fall in one only |")  # fmt: skip
    print("|---|---:|---:|---|---|---|")
    for tile, o in overview.items():
      v, w = o["mean_v_xy_error"], o["mean_w_z_error"]
      print(f"| {tile} | {o['falls_warp']}/{o['cases']} | {o['falls_c']}/{o['cases']} | {v[0]:.3f} / {v[1]:.3f} "
            f"| {w[0]:.3f} / {w[1]:.3f} | {', '.join(o['fall_in_one_only']) or '-'} |")  # fmt: skip
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
