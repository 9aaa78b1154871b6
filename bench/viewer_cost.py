"""What one viewer frame costs on the host, against the simulation step, at several world counts.

  python bench/viewer_cost.py --checkpoint tests/data/g1_flat_walking/model.pt --nworld 1 4 16 64

For each world count: the env step with the policy (ms), then the viewer's own work per frame:
reading the poses and signals from the device, the batched pose update of every shape, the plot
history (ms, no browser connected: viser still serialises every message). The real-time factor the
host allows is policy_dt / (step + frame). Writes OUT/viewer_cost.json.
"""

from __future__ import annotations

import argparse
import pathlib
import platform
import socket
import time

import numpy as np
import torch

from catwarp.records import write_json


def _port() -> int:
  with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    return s.getsockname()[1]


def measure(checkpoint: str, nworld: int, device: str, frames: int) -> dict:
  from catwarp.cli import facing_forward
  from catwarp.evaluate import env_and_policy_from_checkpoint
  from catwarp.viewer import LiveViewer, open_server

  env, policy = env_and_policy_from_checkpoint(checkpoint, nworld, device, edit=facing_forward)
  server = open_server("127.0.0.1", _port())
  try:
    viewer = LiveViewer(server, env, policy)
    obs = env.view("obs")
    for _ in range(5):  # warm: compiled kernels, torch's first calls
      with torch.no_grad():
        env.step(policy.mu(obs))
      viewer.panels.push(0.0, viewer.reader.read())
      viewer.frame()
    step, frame = [], []
    for k in range(frames):
      t0 = time.perf_counter()
      with torch.no_grad():
        env.step(policy.mu(obs))
      if device.startswith("cuda"):
        torch.cuda.synchronize()
      t1 = time.perf_counter()
      viewer.panels.push(k * env.policy_dt, viewer.reader.read())
      viewer.frame()
      viewer.panels.refresh(0)  # as the loop does: at PLOT_HZ
      t2 = time.perf_counter()
      step.append(t1 - t0)
      frame.append(t2 - t1)
    step_ms, frame_ms = 1e3 * float(np.median(step)), 1e3 * float(np.median(frame))
    return {
      "nworld": nworld, "shapes": len(viewer.scene.handles), "step_ms": step_ms, "frame_ms": frame_ms,
      "frame_ms_per_world": frame_ms / nworld, "realtime_factor_bound": 1e3 * env.policy_dt / (step_ms + frame_ms),
    }  # fmt: skip
  finally:
    server.stop()


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--checkpoint", required=True)
  p.add_argument("--nworld", type=int, nargs="+", default=[1, 4, 16, 64])
  p.add_argument("--device", default="cpu")
  p.add_argument("--frames", type=int, default=50)
  p.add_argument("--out", default="bench/results/viewer_cost")
  args = p.parse_args(argv)
  import mujoco_warp
  import viser
  import warp as wp

  rows = []
  for n in args.nworld:
    rows.append(measure(args.checkpoint, n, args.device, args.frames))
    r = rows[-1]
    print(f"{n:4d} worlds: step {r['step_ms']:7.2f} ms, frame {r['frame_ms']:6.2f} ms "
          f"({r['frame_ms_per_world']:.3f} ms/world), real-time factor <= {r['realtime_factor_bound']:.2f}", flush=True)  # fmt: skip
  device = args.device if args.device == "cpu" else torch.cuda.get_device_name(0)
  payload = {
    "device": device, "host": platform.processor() or platform.machine(), "cpu_count": __import__("os").cpu_count(),
    "date": time.strftime("%Y-%m-%d %H:%M"), "checkpoint": args.checkpoint, "frames": args.frames,
    "versions": {"warp": wp.__version__, "mujoco_warp": mujoco_warp.__version__, "viser": viser.__version__,
                 "torch": torch.__version__},
    "rows": rows,
  }  # fmt: skip
  out = pathlib.Path(args.out) / "viewer_cost.json"
  write_json(out, payload)
  print(f"wrote {out}")
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
