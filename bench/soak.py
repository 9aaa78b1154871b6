"""Soak: one long `catwarp train`, its memory sampled while it runs, its throughput from its history.

  python bench/soak.py --minutes 25 --nworld 4096 --out bench/results/soak

Every --interval-s (default 60) the training process's host RSS (/proc/PID/status) and device memory
(its row of `nvidia-smi --query-compute-apps`: Warp's pool and torch's allocator together; in a
container, GPU 0's memory in use; null without nvidia-smi) are sampled. After the run, its checkpoint's history gives env-steps/s per
iteration, averaged per minute of training. OUT/soak.json holds the samples, the per-minute
throughput and three verdicts, judged after the first --settle-min minutes (compilation, first
allocations): device memory flat (grows by at most --max-gpu-growth-mib), no host RSS growth beyond
--max-rss-growth-mib (the run's history grows by a few kB per iteration by design), throughput steady
(no minute below --min-throughput-ratio of the settled minutes' median). OUT/soak.png draws the three.
Options this script does not know go to `catwarp train`. Ctrl-C stops the training (it saves) and
the file is still written.
"""

from __future__ import annotations

import argparse
import pathlib
import shutil
import signal
import subprocess
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from common import environment_facts, write_json  # noqa: E402


def parse(argv: list[str] | None):
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--task", default="g1-flat")
  p.add_argument("--nworld", type=int, default=4096)
  p.add_argument("--minutes", type=float, default=25.0, help="training wall time")
  p.add_argument("--interval-s", type=float, default=60.0, help="seconds between memory samples")
  p.add_argument("--settle-min", type=float, default=2.0, help="minutes left out of the verdicts")
  p.add_argument("--max-gpu-growth-mib", type=float, default=64.0)
  p.add_argument("--max-rss-growth-mib", type=float, default=256.0)
  p.add_argument("--min-throughput-ratio", type=float, default=0.85)
  p.add_argument("--device", default=None)
  p.add_argument("--out", default="runs/bench/soak")
  args, train_args = p.parse_known_args(argv)
  if args.minutes <= 0 or args.interval_s <= 0 or args.nworld < 1:
    p.error("--minutes and --interval-s must be > 0 and --nworld >= 1")
  return args, train_args


def host_rss_mib(pid: int) -> float | None:
  """Resident set size of process pid in MiB (Linux), None once it has gone."""
  try:
    for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
      if line.startswith("VmRSS:"):
        return int(line.split()[1]) / 1024.0
  except (FileNotFoundError, ProcessLookupError):
    return None
  return None


def _nvidia_smi(query: str) -> list[list[str]]:
  if shutil.which("nvidia-smi") is None:
    return []
  try:
    out = subprocess.run(
      ["nvidia-smi", query, "--format=csv,noheader,nounits"], capture_output=True, text=True, timeout=20
    ).stdout
  except (subprocess.SubprocessError, OSError):
    return []
  return [[x.strip() for x in ln.split(",")] for ln in out.strip().splitlines() if ln.strip()]


def gpu_mib(pid: int) -> float | None:
  """Device memory of process pid in MiB: its nvidia-smi row, or (in a container, where nvidia-smi
  sees other process ids) the memory in use on GPU 0, nothing else running there; None without a GPU."""
  rows = _nvidia_smi("--query-compute-apps=pid,used_memory")
  mine = [float(r[1]) for r in rows if len(r) == 2 and r[0].isdigit() and int(r[0]) == pid]
  if mine:
    return sum(mine)
  total = _nvidia_smi("--query-gpu=memory.used")
  return float(total[0][0]) if total and total[0] and total[0][0].replace(".", "").isdigit() else None


def per_minute(history: list[dict]) -> list[dict]:
  """Mean env-steps/s of the iterations in each minute of training time (elapsed_s)."""
  minutes: dict[int, list[float]] = {}
  for h in history:
    minutes.setdefault(int(h["elapsed_s"] // 60), []).append(h["env_steps_per_s"])
  return [{"minute": m, "iterations": len(v), "env_steps_per_s": sum(v) / len(v)} for m, v in sorted(minutes.items())]


def verdicts(samples: list[dict], minutes: list[dict], args) -> dict:
  """Flat device memory, no host RSS growth and steady throughput, after the settling minutes."""
  settled = [s for s in samples if s["t_s"] >= 60 * args.settle_min]

  def growth(key):
    vals = [s[key] for s in settled if s[key] is not None]
    return (max(vals) - vals[0]) if len(vals) >= 2 else None

  gpu, rss = growth("gpu_mib"), growth("rss_mib")
  tp = sorted(m["env_steps_per_s"] for m in minutes if m["minute"] >= args.settle_min)
  median = tp[len(tp) // 2] if tp else None
  ratio = (tp[0] / median) if tp and median else None
  return {
    "gpu_growth_mib": gpu,
    "gpu_flat": None if gpu is None else gpu <= args.max_gpu_growth_mib,
    "rss_growth_mib": rss,
    "rss_flat": None if rss is None else rss <= args.max_rss_growth_mib,
    "throughput_min_over_median": ratio,
    "throughput_steady": None if ratio is None else ratio >= args.min_throughput_ratio,
  }


def plot(result: dict, out: pathlib.Path) -> None:
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  fig, axes = plt.subplots(1, 3, figsize=(15, 3.6))
  t = [s["t_s"] / 60 for s in result["samples"]]
  for ax, key, title in zip(axes[:2], ("gpu_mib", "rss_mib"), ("device memory (nvidia-smi), MiB", "host RSS, MiB")):
    pts = [(x, s[key]) for x, s in zip(t, result["samples"]) if s[key] is not None]
    if pts:
      ax.plot(*zip(*pts), marker=".")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel(f"{result.get('sample_clock', 'process wall time')} (min)")
  m = result["throughput_per_minute"]
  axes[2].plot([x["minute"] + 0.5 for x in m], [x["env_steps_per_s"] for x in m], marker="o")
  axes[2].set_title("env-steps/s per minute of training", fontsize=9)
  axes[2].set_xlabel("training time (min)")
  for ax in axes:
    ax.grid(alpha=0.3)
  fig.suptitle(f"soak: {result['task']}, {result['nworld']} worlds, {result['device']}", fontsize=10)
  fig.tight_layout()
  fig.savefig(out, dpi=110)
  plt.close(fig)


def main(argv: list[str] | None = None) -> int:
  import torch

  args, train_args = parse(argv)
  out = pathlib.Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  cmd = [
    sys.executable, "-m", "catwarp.cli", "train", args.task, "--env.nworld", str(args.nworld),
    "--run.max-time-s", str(60 * args.minutes), "--run.max-iterations", "100000000", "--run.log-dir", str(out),
    "--run.run-name", "run", "--run.overwrite", "--run.no-console",
  ] + (["--env.device", args.device] if args.device else []) + train_args  # fmt: skip
  samples: list[dict] = []
  t0 = time.perf_counter()
  with open(out / "train.txt", "w") as log:
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
    try:
      while proc.poll() is None:
        rss = host_rss_mib(proc.pid)
        if rss is not None:
          samples.append({"t_s": time.perf_counter() - t0, "rss_mib": rss, "gpu_mib": gpu_mib(proc.pid)})
        try:
          proc.wait(timeout=args.interval_s)
        except subprocess.TimeoutExpired:
          pass
    except KeyboardInterrupt:  # the training finishes its iteration and saves
      proc.send_signal(signal.SIGINT)
      proc.wait()
  payload = (
    torch.load(out / "run" / "model.pt", map_location="cpu", weights_only=False)
    if (out / "run" / "model.pt").is_file()
    else None
  )
  history = payload["history"] if payload else []
  minutes = per_minute(history)
  result = {
    **environment_facts(), "task": args.task, "nworld": args.nworld, "train_args": train_args,
    "minutes": args.minutes, "interval_s": args.interval_s, "exit_code": proc.returncode,
    "process_wall_s": time.perf_counter() - t0, "iterations": len(history),
    "samples": samples, "throughput_per_minute": minutes, "verdicts": verdicts(samples, minutes, args),
  }  # fmt: skip
  write_json(out / "soak.json", result)
  plot(result, out / "soak.png")
  v = result["verdicts"]
  print(
    f"soak: exit {proc.returncode}, {len(history)} iterations, {len(samples)} samples | device memory growth "
    f"{v['gpu_growth_mib']} MiB, host RSS growth {v['rss_growth_mib']} MiB, slowest minute / median "
    f"{v['throughput_min_over_median']}"
  )
  return 0 if proc.returncode == 0 else 1


if __name__ == "__main__":
  sys.exit(main())
