"""The viewer's pictures for the docs: a screenshot of the page and a GIF of a replay, rendered in
headless Chromium (Debian's, driven by Playwright) from a recording.

  python bench/viewer_pictures.py --checkpoint tests/data/g1_flat_walking/model.pt --out docs

records --seconds of the policy (robots facing +x in their lanes, --command tracked) on the CPU
into --recording (default runs/viewer/recording.npz), then plays it back with `catwarp view --replay`'s viewer and writes
OUT/viewer.png (the page), OUT/viewer_panels.png (the side panel, every plot) and OUT/viewer.gif (the scene, --fps frames per
simulated second, --width x --height pixels).
"""

from __future__ import annotations

import argparse
import io
import pathlib
import shutil
import socket
import sys
import threading
import time

import numpy as np

BROWSER_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                "--disable-sync", "--no-first-run", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]  # fmt: skip


def record(checkpoint: str, seconds: float, command, nworld: int, path: pathlib.Path) -> pathlib.Path:
  import torch

  from catwarp.cli import facing_forward
  from catwarp.evaluate import env_and_policy_from_checkpoint
  from catwarp.recording import recorder_for

  env, policy = env_and_policy_from_checkpoint(checkpoint, nworld, "cpu", command=tuple(command), edit=facing_forward)
  rec = recorder_for(env, nworld, {"checkpoint": checkpoint, "command": list(command)})
  obs = env.view("obs")
  rec.capture()
  with torch.no_grad():
    for _ in range(int(round(seconds / env.policy_dt))):
      env.step(policy.mu(obs))
      rec.capture()
  return rec.recording().save(path)


def _wait_settled(page, seconds: float) -> None:
  time.sleep(seconds)
  page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--checkpoint", required=True)
  p.add_argument("--out", default="docs")
  p.add_argument("--recording", default="runs/viewer/recording.npz")
  p.add_argument("--seconds", type=float, default=4.0)
  p.add_argument("--command", type=float, nargs=3, default=(0.6, 0.0, 0.0))
  p.add_argument("--nworld", type=int, default=3)
  p.add_argument("--fps", type=float, default=10.0)
  p.add_argument("--width", type=int, default=1280)
  p.add_argument("--height", type=int, default=760)
  args = p.parse_args(argv)
  chromium = shutil.which("chromium") or shutil.which("chromium-browser")
  if chromium is None:
    print("viewer_pictures: needs Debian's chromium (apt-get install chromium)", file=sys.stderr)
    return 2
  from PIL import Image
  from playwright.sync_api import sync_playwright

  from catwarp.recording import Recording
  from catwarp.viewer import ReplayViewer, open_server, url

  out = pathlib.Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  rec = Recording.load(record(args.checkpoint, args.seconds, args.command, args.nworld, pathlib.Path(args.recording)))
  with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
  server = open_server("127.0.0.1", port)
  viewer = ReplayViewer(server, rec)
  viewer.camera.tau = 0.02  # frames are far apart in wall time: the camera keeps up with each
  viewer._toggle_pause()  # the frames are chosen by seek(), one at a time
  loop = threading.Thread(target=viewer.run, daemon=True)
  loop.start()
  try:
    with sync_playwright() as pw:
      browser = pw.chromium.launch(executable_path=chromium, args=BROWSER_ARGS)
      page = browser.new_page(viewport={"width": args.width, "height": args.height})
      page.goto(url(server))
      page.get_by_role("button", name="Play").wait_for(timeout=60_000)
      close = page.locator(".mantine-Notification-closeButton")  # software rendering's notice
      if close.count():
        close.first.dispatch_event("click")
      viewer._later(lambda: viewer.seek(rec.steps - 1))
      _wait_settled(page, 4.0)
      viewer._later(lambda: viewer.seek(rec.steps - 1))
      _wait_settled(page, 2.0)
      page.screenshot(path=str(out / "viewer.png"))
      page.set_viewport_size({"width": args.width, "height": 2200})  # every plot, for the panel's picture
      _wait_settled(page, 2.0)
      box = page.locator(".mantine-Paper-root").first.bounding_box()
      if box:
        page.screenshot(path=str(out / "viewer_panels.png"), clip=box)
      page.set_viewport_size({"width": args.width, "height": args.height})
      _wait_settled(page, 2.0)
      frames = []
      every = max(1, int(round(1.0 / (args.fps * rec.dt))))
      panel = page.locator(".mantine-Paper-root").first.bounding_box()  # the control panel, right
      scene_w = int(panel["x"]) - 8 if panel else int(args.width * 0.7)
      for k in range(0, rec.steps, every):
        viewer._later(lambda k=k: viewer.seek(k))
        _wait_settled(page, 0.25)
        shot = Image.open(io.BytesIO(page.screenshot(clip={"x": 0, "y": 0, "width": scene_w, "height": args.height})))
        small = shot.convert("RGB").resize((scene_w // 2, args.height // 2), Image.LANCZOS)
        frames.append(small.quantize(colors=96, method=Image.Quantize.MEDIANCUT))
      browser.close()
  finally:
    viewer.stop()
    loop.join(timeout=10)
    server.stop()
  frames[0].save(out / "viewer.gif", save_all=True, append_images=frames[1:], duration=int(1000 / args.fps), loop=0,
                 optimize=True)  # fmt: skip
  print(f"wrote {out / 'viewer.png'}, {out / 'viewer.gif'} ({len(frames)} frames) from {args.recording}")
  return 0


if __name__ == "__main__":
  np.set_printoptions(precision=3)
  sys.exit(main())
