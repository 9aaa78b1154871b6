"""catwarp's g1-flat against mjlab's G1 velocity task: training env-steps/s, same nworld, same GPU.

Each side runs in its own process and Python environment (mjlab pins mujoco 3.11; catwarp uses 4.x):
  1. mjlab_g1.py under --mjlab-path (prepended) and --mjlab-fallback (appended to sys.path);
  2. `catwarp bench throughput` for the same world counts, once with catwarp's defaults and once
     with mjlab's solver settings (its Newton and line-search iteration counts, read from step 1),
     so that the cheaper solver settings alone cannot explain the ratio.
Writes bench/results/peer_mjlab_<device>.json and a PNG, and prints the table.

  python bench/peers/compare.py --nworld 4096 8192 --mjlab-path /tmp/mjsite --mjlab-fallback /tmp/mjback
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import shlex
import subprocess
import sys
import tempfile

HERE = pathlib.Path(__file__).resolve().parent


@dataclasses.dataclass
class Compare:
  """Run both trainers and write the side-by-side JSON."""

  nworld: tuple[int, ...] = (4096, 8192)
  """World counts, the same for both."""
  mjlab_path: tuple[str, ...] = ()
  """Folders with mjlab and its mujoco/mujoco-warp, put first on the mjlab process's PYTHONPATH."""
  mjlab_fallback: tuple[str, ...] = ()
  """Folders appended to the mjlab process's sys.path (libraries the image may already have)."""
  mjlab_iterations: int = 10
  """PPO iterations timed on mjlab's side."""
  iterations: int = 10
  """PPO iterations timed on catwarp's side."""
  catwarp_json: str | None = None
  """Use this `catwarp bench throughput` JSON (same GPU, same call) for the default run instead of
  measuring it again."""
  matched_solver: bool = True
  """Also run catwarp with mjlab's solver iteration counts."""
  device: str = "cuda:0"
  out: str | None = None
  """JSON path; None writes bench/results/peer_mjlab_<device>.json (PNG beside it)."""
  catwarp_args: str = ""
  """More arguments for `catwarp bench throughput`, one string (e.g. "--steps 50")."""
  mjlab_args: str = ""
  """More arguments for mjlab_g1.py, one string (e.g. "--warmup 1")."""
  mjlab_script: str = str(HERE / "mjlab_g1.py")
  """The mjlab side's script (tests put a stand-in here)."""


def _run(cmd: list[str], env: dict) -> None:
  print("+", " ".join(cmd), flush=True)
  proc = subprocess.run(cmd, env=env)
  if proc.returncode != 0:
    raise SystemExit(f"compare: {cmd[1] if len(cmd) > 1 else cmd[0]} failed with exit code {proc.returncode}")


def run_mjlab(cfg: Compare, out: pathlib.Path) -> dict:
  env = dict(os.environ)
  env["PYTHONPATH"] = os.pathsep.join([*cfg.mjlab_path, env.get("PYTHONPATH", "")]).strip(os.pathsep)
  boot = (
    f"import runpy, sys; sys.path.extend({list(cfg.mjlab_fallback)!r}); "
    f"sys.argv = ['mjlab_g1.py', *sys.argv[1:]]; runpy.run_path({cfg.mjlab_script!r}, run_name='__main__')"
  )
  args = ["--nworld", *map(str, cfg.nworld), "--iterations", str(cfg.mjlab_iterations), "--device", cfg.device,
          "--out", str(out), *shlex.split(cfg.mjlab_args)]  # fmt: skip
  _run([sys.executable, "-c", boot, *args], env)
  return json.loads(out.read_text())


def run_catwarp(cfg: Compare, out: pathlib.Path, extra: list[str]) -> dict:
  args = ["--nworld", *map(str, cfg.nworld), "--iterations", str(cfg.iterations), "--device", cfg.device,
          "--no-baseline", "--out", str(out), *shlex.split(cfg.catwarp_args), *extra]  # fmt: skip
  _run([sys.executable, "-m", "catwarp.cli", "bench", "throughput", *args], dict(os.environ))
  return json.loads(out.read_text())


def _by_n(payload: dict) -> dict[int, dict]:
  return {r["nworld"]: r for r in payload["results"]}


def compare(cfg: Compare) -> dict:
  from catwarp.records import write_json

  if not cfg.nworld or min(cfg.nworld) < 1:
    raise SystemExit(f"compare: --nworld needs values >= 1, got {cfg.nworld}")
  with tempfile.TemporaryDirectory(prefix="catwarp-peer-") as scratch:  # the two sides' JSON, read back
    tmp = pathlib.Path(scratch)
    mjlab = run_mjlab(cfg, tmp / "mjlab.json")
    if cfg.catwarp_json:
      ours = json.loads(pathlib.Path(cfg.catwarp_json).read_text())
      missing = set(cfg.nworld) - set(_by_n(ours))
      if missing:
        raise SystemExit(f"compare: {cfg.catwarp_json} has no rows for nworld {sorted(missing)}")
    else:
      ours = run_catwarp(cfg, tmp / "catwarp.json", [])
    matched = None
    if cfg.matched_solver:
      sim = mjlab["results"][0]["sim"]
      extra = [f"--task-options=--robot.iterations {sim['iterations']} --robot.ls-iterations {sim['ls_iterations']}"]
      matched = run_catwarp(cfg, tmp / "catwarp_matched.json", extra)
  if ours["device"] != mjlab["device"]:
    raise SystemExit(f"compare: the two sides ran on different devices ({ours['device']} vs {mjlab['device']})")
  rows = []
  for n in cfg.nworld:
    o, m = _by_n(ours)[n], _by_n(mjlab)[n]
    row = {
      "nworld": n,
      "catwarp_training": o["training"],
      "catwarp_update_share": o["update_share"],
      "mjlab_training": m["training"],
      "mjlab_update_share": m["update_share"],
      "ratio": o["training"] / m["training"],
    }
    if matched:
      mm = _by_n(matched)[n]
      row["catwarp_matched_solver_training"] = mm["training"]
      row["ratio_matched_solver"] = mm["training"] / m["training"]
    rows.append(row)
  payload = {
    "device": ours["device"],
    "date": mjlab["date"],
    "units": "training env-steps/s (rollout + PPO update; one env-step = one policy step of one world)",
    "rows": rows,
    "catwarp": ours,
    "catwarp_matched_solver": matched,
    "mjlab": mjlab,
  }
  tag = ours["device"].replace(" ", "_").lower()
  out = pathlib.Path(cfg.out) if cfg.out else pathlib.Path("bench/results") / f"peer_mjlab_{tag}.json"
  write_json(out, payload)
  plot(rows, out.with_suffix(".png"), ours["device"])
  print(table(rows))
  print(f"wrote {out} and {out.with_suffix('.png')}")
  return payload


def table(rows: list[dict]) -> str:
  lines = [
    f"{'nworld':>7} {'catwarp':>11} {'catwarp*':>11} {'mjlab':>11} {'ratio':>6} {'ratio*':>6}   (* = mjlab's solver iterations)"
  ]
  for r in rows:
    mm = r.get("catwarp_matched_solver_training")
    lines.append(
      f"{r['nworld']:>7} {r['catwarp_training']:>11.0f} {mm if mm is None else f'{mm:.0f}':>11} {r['mjlab_training']:>11.0f} "
      f"{r['ratio']:>6.2f} {'-' if mm is None else format(r['ratio_matched_solver'], '.2f'):>6}"
    )
  return "\n".join(lines)


def plot(rows: list[dict], path: pathlib.Path, device: str) -> None:
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  series = [
    ("catwarp", "catwarp_training"),
    ("catwarp, mjlab's solver iterations", "catwarp_matched_solver_training"),
    ("mjlab", "mjlab_training"),
  ]
  series = [(label, key) for label, key in series if all(key in r for r in rows)]
  fig, ax = plt.subplots(figsize=(6, 4))
  width = 0.8 / len(series)
  for i, (label, key) in enumerate(series):
    ax.bar([j + i * width for j in range(len(rows))], [r[key] for r in rows], width, label=label)
  ax.set_xticks([j + width * (len(series) - 1) / 2 for j in range(len(rows))], [str(r["nworld"]) for r in rows])
  ax.set_xlabel("nworld")
  ax.set_ylabel("training env-steps/s")
  ax.set_title(f"G1 velocity tracking, training throughput on {device}", fontsize=9)
  ax.legend(fontsize=8)
  ax.grid(axis="y", alpha=0.3)
  fig.tight_layout()
  fig.savefig(path, dpi=110)


if __name__ == "__main__":
  import tyro

  compare(tyro.cli(Compare))
