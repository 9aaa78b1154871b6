"""How the symmetry coefficient changes the first minutes of a g1-rough run: the KL-adaptive learning
rate, the approximate KL, the action std and the curriculum's mean level against training seconds,
for the runs of this folder (sym1 seed 0 and 1, sym01, sym0; all seed 0 but the second).

  python3 bench/results/h100_20261225_0549/dynamics.py

All four ran on one H100 from one tree (their JSONs' device and source, copied into dynamics.json).
Reads the curves of each time_to_walk.json and sym1/seed1_history.json (seed 1's last checkpoint's
history, 85 s); writes dynamics.png and dynamics.json (each figure at 10, 30, 60, 85, 120 and 180 s of
training, the nearest sample at or before it).
"""

from __future__ import annotations

import json
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

HERE = pathlib.Path(__file__).resolve().parent
KEYS = ("lr", "approx_kl", "action_std", "terrain_level", "track_lin", "fall_rate")
AT_S = (10, 30, 60, 85, 120, 180)


def runs() -> dict[str, dict[str, list[float]]]:
  """Run name -> {elapsed_s, and each of KEYS: lists of the same length}."""
  out = {}
  for folder, beta in (("sym1", "1.0"), ("sym01", "0.1"), ("sym0", "0")):
    table = json.loads((HERE / folder / "time_to_walk.json").read_text())
    for key, row in table["rows"].items():
      out[f"beta {beta}, seed {row['seed']} ({key})"] = {k: row["curve"][k] for k in ("elapsed_s", *KEYS)}
  hist = json.loads((HERE / "sym1" / "seed1_history.json").read_text())
  out["beta 1.0, seed 1 (killed at 85 s)"] = {k: hist[k] for k in ("elapsed_s", *KEYS)}
  return out


def at(curve: dict[str, list[float]], t: float) -> dict[str, float] | None:
  idx = [i for i, s in enumerate(curve["elapsed_s"]) if s <= t]
  if not idx or curve["elapsed_s"][-1] < t - 5:  # the run did not last that long
    return None
  return {k: round(curve[k][idx[-1]], 5) for k in KEYS}


def main() -> None:
  data = runs()
  summary = {name: {f"{t}s": at(c, t) for t in AT_S} for name, c in data.items()}
  table = json.loads((HERE / "sym1" / "time_to_walk.json").read_text())  # every run's machine and tree
  record = {"device": table["device"], "source": table["source"], "versions": table["versions"], "runs": summary}
  (HERE / "dynamics.json").write_text(json.dumps(record, indent=1) + "\n")
  fig, axes = plt.subplots(2, 3, figsize=(15, 8), constrained_layout=True)
  for ax, key in zip(axes.flat, KEYS):
    for name, c in data.items():
      t = [s for s in c["elapsed_s"] if s <= 180]
      ax.plot(t, c[key][: len(t)], label=name)
    ax.set_title(key)
    ax.set_xlabel("training s")
    if key in ("lr", "approx_kl"):
      ax.set_yscale("log")
  axes.flat[0].legend(fontsize=8)
  fig.suptitle("g1-rough, H100, 2026-12-25: the symmetry coefficient and the KL-adaptive learning rate")
  fig.savefig(HERE / "dynamics.png", dpi=80)
  for name, rows in summary.items():
    print(name)
    for t, r in rows.items():
      print(f"  {t:>5}", r)


if __name__ == "__main__":
  main()
