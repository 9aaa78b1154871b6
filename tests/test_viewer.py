"""The viewer's parts on the CPU: the scene's shapes, the signals against the env's buffers, the
recordings, the option checks and the pacing; then the page itself in headless Chromium."""

import json
import shutil
import socket
import threading
import time

import mujoco
import numpy as np
import pytest
import torch

from catwarp.cli import facing_forward, main
from catwarp.evaluate import env_and_policy_from_checkpoint
from catwarp.readouts import SignalReader
from catwarp.recording import Recording, RecordingError, recorder_for
from catwarp.scene import SceneGeometry, display_offsets, quat_to_mat, scene_geometry, task_geometry
from tests.helpers import WALKING_G1


@pytest.fixture(scope="module")
def walking():
  """The kept walking policy in 3 worlds facing +x, on the CPU."""
  return env_and_policy_from_checkpoint(str(WALKING_G1), 3, "cpu", command=(0.5, 0.0, 0.0), edit=facing_forward)


def test_quat_to_mat_matches_mujoco():
  rng = np.random.default_rng(0)
  q = rng.normal(size=(5, 4))
  q /= np.linalg.norm(q, axis=1, keepdims=True)
  want = np.zeros((5, 9))
  for i in range(5):
    mujoco.mju_quat2Mat(want[i], q[i])
  np.testing.assert_allclose(quat_to_mat(q).reshape(5, 9), want, atol=1e-12)


@pytest.mark.parametrize("robot", ["g1", "solo12"])
def test_every_body_is_drawn_with_its_meshes_in_the_simulated_bodys_frame(robot):
  from catwarp.robots.g1 import G1
  from catwarp.robots.solo12 import SOLO12

  d = {"g1": G1, "solo12": SOLO12}[robot]
  mjm, visuals = d.build_model(d.options()), d.build_visuals()
  for b in range(1, mjm.nbody):  # the visual model's body frames are the simulated ones
    v = visuals.body(mjm.body(b).name).id
    np.testing.assert_allclose(visuals.body_pos[v], mjm.body_pos[b], atol=1e-9)
    np.testing.assert_allclose(visuals.body_quat[v], mjm.body_quat[b], atol=1e-9)
  geo = scene_geometry(mjm, visuals)
  with_mesh = {s.body for s in geo.shapes if s.layer == "visual"}
  meshed = {mjm.body(visuals.geom_bodyid[g]).name for g in range(visuals.ngeom) if visuals.geom_type[g] == 7}
  assert {mjm.body(b).name for b in with_mesh} == meshed  # every body the package has a mesh for
  # the collision layer holds every collider, placed as MuJoCo places it: a capsule's centre
  centres = {s.body: s.vertices.mean(0) for s in geo.shapes if s.layer == "collision"}
  caps = [g for g in range(mjm.ngeom) if mjm.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE]
  alone = [g for g in caps if sum(mjm.geom_bodyid == mjm.geom_bodyid[g]) == 1]  # one geom in its body
  assert alone
  for g in alone:
    np.testing.assert_allclose(centres[int(mjm.geom_bodyid[g])], mjm.geom_pos[g], atol=2e-3)


def test_a_box_tasks_box_and_pillars_are_drawn_from_their_colliders():
  from catwarp.tasks import make_task

  task = make_task("g1-box")
  mjm = task.build_model()
  geo = scene_geometry(mjm, task.description.build_visuals())
  for name in ("box", "start_pillar", "target_pillar"):
    b = mjm.body(name).id
    layers = sorted(s.layer for s in geo.shapes if s.body == b)
    assert layers == ["collision", "visual"], name
  box = next(s for s in geo.shapes if s.body == mjm.body("box").id)
  np.testing.assert_allclose(np.ptp(box.vertices, 0), task.box_cfg.size, atol=1e-6)


def test_scene_geometry_round_trips_through_arrays(tmp_path):
  from catwarp.robots.solo12 import SOLO12

  geo = scene_geometry(SOLO12.build_model(SOLO12.options()), SOLO12.build_visuals())
  np.savez(tmp_path / "g.npz", **geo.to_arrays())
  back = SceneGeometry.from_arrays(np.load(tmp_path / "g.npz"))
  assert back.body_names == geo.body_names and len(back.shapes) == len(geo.shapes)
  for a, b in zip(geo.shapes, back.shapes):
    assert (a.body, a.layer, a.color) == (b.body, b.layer, b.color)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)


def test_the_live_viewer_draws_every_world_where_it_is(walking):
  from catwarp.viewer import LiveViewer, open_server

  env, policy = walking
  server = open_server("127.0.0.1", _free_port())
  try:
    viewer = LiveViewer(server, env, policy)
    viewer.run(seconds=0.1, realtime=False)
    assert viewer.t == pytest.approx(0.1)
    xpos, xquat = env.d.xpos.numpy(), env.d.xquat.numpy()
    shown = [(b, h) for layer, b, h in viewer.scene.handles if layer == "visual"]
    assert len(shown) >= env.mjm.nbody - 1  # every robot body, in one or two colours
    for b, h in shown:  # one batched update per shape: every world's pose, in its lane
      np.testing.assert_allclose(h.batched_positions, xpos[:, b] + viewer.scene.offsets, atol=1e-5)
      np.testing.assert_allclose(h.batched_wxyzs, xquat[:, b], atol=1e-6)
    assert viewer.clock.value == "0.10"
  finally:
    server.stop()


def test_heightfield_mesh_matches_the_tiles_and_the_viewer_draws_the_terrain_once():
  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.scene import hfield_mesh
  from catwarp.tasks import make_task
  from catwarp.terrain import TerrainConfig

  terrain = TerrainConfig(kinds=("slope", "checker"), levels=1, tile_size=2.0, resolution=0.1, platform=0.5, border=1.0)
  env = Env(make_task("g1-rough", terrain=terrain), EnvConfig(nworld=2, device="cpu", graph=False))
  mjm = env.mjm
  g = mjm.geom("terrain_0_slope").id
  mesh = hfield_mesh(mjm, g, stride=1)
  assert len(mesh.vertices) == 21 * 21 and len(mesh.faces) == 2 * 20 * 20
  d = mujoco.MjData(mjm)
  mujoco.mj_forward(mjm, d)
  geomid = np.zeros(1, np.int32)
  for x, y, z in mesh.vertices[::37]:  # a vertex, in the world: where MuJoCo's ray meets the tile
    px, py, pz = np.array([x, y, z]) + mjm.geom_pos[g]
    dist = mujoco.mj_ray(mjm, d, np.array([px + 1e-4, py + 2e-4, 5.0]), np.array([0.0, 0.0, -1.0]), None, 1, -1, geomid)
    assert 5.0 - dist == pytest.approx(pz, abs=2e-3)
  geo = task_geometry(env)
  assert len(geo.statics) == 2 + 4  # two tiles and the four border heightfields, once
  # its signals: each world's level, not the families whose per-world value means nothing alone
  reader = SignalReader(env, 2)
  assert "terrain_level" in reader.names and not [
    n for n in reader.names if n.startswith(("terrain_share_L", "terrain_level_"))
  ]
  env.step(torch.zeros((2, 12)))
  values, metric_names = reader.read(), [m.name for m in env.task.metrics]
  for name in ("terrain_level", "push_rate", "track_err"):
    got = values[:, reader.names.index(name)]
    np.testing.assert_allclose(got, env.view("metrics")[:2, metric_names.index(name)].numpy(), rtol=1e-6)
  assert all(s.body != 0 for s in geo.shapes)  # the robots' shapes, per world
  np.testing.assert_array_equal(display_offsets(env, 2), 0.0)  # drawn where they walk


def test_worlds_are_drawn_in_lanes_on_flat_ground(walking):
  env, _ = walking
  off = display_offsets(env, 3, spacing=2.0)
  np.testing.assert_allclose(off, [[0, -2, 0], [0, 0, 0], [0, 2, 0]])
  env.reset()
  qpos = env.d.qpos.numpy()
  np.testing.assert_allclose(qpos[:, 3:7], np.tile([1, 0, 0, 0], (3, 1)), atol=1e-6)  # facing +x: the lanes hold


def test_the_signals_are_the_envs_buffers(walking):
  env, policy = walking
  reader = SignalReader(env, 2)
  obs = env.view("obs")
  for _ in range(3):
    env.step(policy.mu(obs).detach())
  values = reader.read()
  assert values.shape == (2, len(reader.names))
  col = {n: i for i, n in enumerate(reader.names)}
  np.testing.assert_allclose(values[:, col["reward"]], env.reward.numpy()[:2], rtol=1e-6)
  np.testing.assert_allclose(values[:, col["delta"]], env.delta.numpy()[:2], rtol=1e-6)
  c, c_max = env.c.numpy()[:2], np.maximum(env.c_max.numpy(), 1e-9)
  for name, sl in env.task.layout.slices().items():
    want = np.clip(c[:, sl] / c_max[sl], 0, 1).max(1) if sl.stop > sl.start else np.zeros(2)
    np.testing.assert_allclose(values[:, col[name]], want, rtol=1e-5, atol=1e-7)
    raw_max = env.c_max.numpy()[sl].max() if sl.stop > sl.start else 0.0
    np.testing.assert_allclose(values[:, col[f"c_max {name}"]], raw_max, rtol=1e-6)
  # the task's own: the command beside the base velocity, whose error is the kernel's track_err
  err = np.hypot(values[:, col["v_x cmd"]] - values[:, col["v_x"]], values[:, col["v_y cmd"]] - values[:, col["v_y"]])
  np.testing.assert_allclose(err, values[:, col["track_err"]], rtol=1e-4, atol=1e-5)
  np.testing.assert_allclose(values[:, col["v_x cmd"]], 0.5)
  # the weighted terms add up to the reward
  np.testing.assert_allclose(
    values[:, col["w_vel r_vel"]] + values[:, col["w_tau r_tau"]], values[:, col["reward"]], rtol=1e-5
  )


def test_set_commands_now_changes_the_command_at_once(walking):
  env, _ = walking
  task = env.task
  task.set_commands(env.io, np.tile([0.3, -0.1, 0.2], (3, 1)), now=True)
  np.testing.assert_allclose(task.commands(), np.tile([0.3, -0.1, 0.2], (3, 1)), atol=1e-7)
  task.set_commands(env.io, np.tile([0.5, 0.0, 0.0], (3, 1)), now=True)


def test_a_recording_round_trips_and_a_bad_one_names_the_option(walking, tmp_path):
  env, policy = walking
  rec = recorder_for(env, 2, {"checkpoint": "test"})
  obs = env.view("obs")
  for _ in range(4):
    env.step(policy.mu(obs).detach())
    rec.capture()
  path = rec.recording().save(tmp_path / "r.npz")
  back = Recording.load(path)
  assert back.steps == 4 and back.nworld == 2 and back.xpos.shape == (4, 2, env.mjm.nbody, 3)
  np.testing.assert_allclose(back.xpos[-1], env.d.xpos.numpy()[:2], rtol=1e-6)
  assert back.meta["task"] == "g1-flat" and back.signal_names == SignalReader(env, 2).names
  assert len(back.geometry.shapes) == len(task_geometry(env).shapes)
  (tmp_path / "bad.npz").write_bytes(b"not a zip")
  with pytest.raises(RecordingError, match="--replay .*not a catwarp recording"):
    Recording.load(tmp_path / "bad.npz")
  with pytest.raises(RecordingError, match="--replay .*no such file"):
    Recording.load(tmp_path / "missing.npz")
  import unittest.mock

  with unittest.mock.patch("numpy.savez_compressed", side_effect=OSError(28, "No space left on device")):
    with pytest.raises(ValueError, match="--record .*could not be written .No space left on device"):
      rec.recording().save(tmp_path / "full.npz")
  assert not list(tmp_path.glob(".full*"))  # no partial file


def test_eval_record_writes_a_recording_the_replay_reads(tmp_path, capsys):
  out, rec = tmp_path / "eval.json", tmp_path / "rollout.npz"
  args = ["eval", "--checkpoint", str(WALKING_G1), "--trials", "3", "--duration-s", "0.2", "--device", "cpu",
          "--output", str(out), "--record", str(rec), "--record-worlds", "2"]  # fmt: skip
  assert main(args) == 0
  r = Recording.load(rec)
  assert r.nworld == 2 and r.steps == 11  # the reset state and 10 steps
  assert json.loads(out.read_text())["trials"] == 3
  assert main(["eval", "--checkpoint", str(WALKING_G1), "--suite", "--record", str(rec)]) == 2
  assert "--record keeps a rollout of the protocol's trials" in capsys.readouterr().err


@pytest.mark.parametrize(
  "extra, message",
  [
    (["--port", "0"], "--port must lie in 1..65535, got 0"),
    (["--port", "99999"], "--port must lie in 1..65535, got 99999"),
    (["--seconds", "-1"], "--seconds must be a finite number >= 0, got -1.0"),
    (["--nworld", "0"], "--nworld must lie in [1, 256]"),
  ],
)
def test_view_rejects_bad_options_before_starting(extra, message, capsys):
  assert main(["view", "--checkpoint", str(WALKING_G1), *extra]) == 2
  assert message in capsys.readouterr().err


def test_view_symmetrize_steps_the_symmetrised_actor(tmp_path, monkeypatch, capsys):
  """catwarp view --symmetrize hands the live viewer the mirror-symmetrised actor (the server and
  the viewer stubbed: what is checked is the policy it gets); with --replay it is an error."""
  import types

  import catwarp.viewer as viewer_module
  from catwarp.symmetry import Symmetrised

  seen = {}

  class Server:
    gui = types.SimpleNamespace(add_markdown=lambda *a, **k: types.SimpleNamespace(remove=lambda: None))

    def stop(self):
      seen["stopped"] = True

  class Viewer:
    def __init__(self, server, env, policy, **kwargs):
      seen["policy"] = policy

    def run(self, seconds=None):
      pass

  monkeypatch.setattr(viewer_module, "open_server", lambda host, port: Server())
  monkeypatch.setattr(viewer_module, "url", lambda server: "http://localhost:0")
  monkeypatch.setattr(viewer_module, "LiveViewer", Viewer)
  args = ["view", "--checkpoint", str(WALKING_G1), "--device", "cpu", "--nworld", "1"]
  assert main([*args, "--symmetrize"]) == 0
  assert isinstance(seen["policy"], Symmetrised) and seen["stopped"]
  assert main(args) == 0 and not isinstance(seen["policy"], Symmetrised)
  assert main(["view", "--replay", str(tmp_path / "r.npz"), "--symmetrize"]) == 2
  assert "--symmetrize steps a live policy" in capsys.readouterr().err


def test_view_needs_a_checkpoint_or_a_recording(tmp_path, capsys):
  assert main(["view"]) == 2
  assert "view needs one of --checkpoint (live) and --replay" in capsys.readouterr().err
  assert main(["view", "--replay", str(tmp_path / "none.npz")]) == 2
  assert "--replay" in capsys.readouterr().err


def test_pacing_never_bursts_to_catch_up():
  from catwarp.viewer import Controls, Viewer

  v = Viewer.__new__(Viewer)  # pace() needs only dt and the speed
  v.dt, v.ctl = 0.02, Controls()
  late = time.perf_counter() - 1.0  # a step that came a second late
  nxt = v.pace(late)
  assert nxt >= time.perf_counter() + 0.015  # one step from now, not 50 steps in the past
  v.ctl.speed = 2.0
  t = time.perf_counter() + 0.01
  assert v.pace(t) == pytest.approx(t + 0.01, abs=1e-3)


# -- the page, in real headless Chromium -------------------------------------------------------------

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
BROWSER_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                "--disable-sync", "--no-first-run", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]  # fmt: skip


def _free_port() -> int:
  with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    return s.getsockname()[1]


def _wait(cond, timeout=20.0, what="condition"):
  end = time.perf_counter() + timeout
  while time.perf_counter() < end:
    if cond():
      return
    time.sleep(0.05)
  raise AssertionError(f"timed out waiting for {what}")


def _field(page, label: str):
  """The input of the GUI row labelled `label`."""
  return page.get_by_text(label, exact=True).locator("xpath=ancestor::div[2]").locator("input").first


def _screenshot(page):
  import io

  from PIL import Image

  shot = Image.open(io.BytesIO(page.screenshot(animations="disabled"))).convert("RGB")
  return np.asarray(shot, np.int16)[:, : int(0.6 * shot.width)]  # the scene, left of the control panel


@pytest.mark.slow
@pytest.mark.skipif(
  CHROMIUM is None, reason="Debian's chromium is not installed (.ci/run installs it: apt-get install chromium)"
)
def test_the_page_shows_the_robots_and_its_controls_drive_the_env():
  """The viewer of the kept walking policy in Chromium. Software rendering shares the CPU with the
  simulation, so the looks and the slider are checked paused (the page's work is the same)."""
  from playwright.sync_api import sync_playwright

  from catwarp.viewer import LiveViewer, open_server, url

  env, policy = env_and_policy_from_checkpoint(str(WALKING_G1), 2, "cpu", edit=facing_forward)
  server = open_server("127.0.0.1", _free_port())
  viewer = LiveViewer(server, env, policy)
  viewer._toggle_pause()
  loop = threading.Thread(target=viewer.run, daemon=True)
  loop.start()
  try:
    with sync_playwright() as p:
      browser = p.chromium.launch(executable_path=CHROMIUM, args=BROWSER_ARGS)
      page = browser.new_page(viewport={"width": 960, "height": 600})
      # software rendering beside another test worker on 2 cores has held a key press past Playwright's
      # default 30 s (the slider's 4th of 8 presses, once in 6 runs): wait longer before calling it a failure
      page.set_default_timeout(120_000)
      page.goto(url(server))
      page.get_by_role("button", name="Play").wait_for(timeout=60_000)
      _wait(lambda: len(server.get_clients()) > 0, what="the page to connect")
      time.sleep(2.0)  # the meshes on their way
      with_robots = _screenshot(page)
      viewer._later(lambda: viewer.scene.show_layer("visual", False))
      time.sleep(2.0)
      without = _screenshot(page)
      changed = (np.abs(with_robots - without).max(-1) > 40).sum()
      assert changed > 500, f"only {changed} pixels differ with and without the robots"
      viewer._later(lambda: viewer.scene.show_layer("visual", True))

      # a command slider: sampling turns off and every world tracks the slider's v_x
      label = page.get_by_text("v_x (m/s)", exact=True)
      thumb = page.locator(f"[id='{label.get_attribute('for')}'] [role=slider]")
      thumb.focus()
      for _ in range(8):  # 0 -> 0.4 m/s in steps of 0.05
        thumb.press("ArrowRight")
      _wait(lambda: np.allclose(env.task.commands()[:, 0], 0.4, atol=1e-6), what="v_x to reach 0.4")
      assert not viewer.sample_box.value

      # the page's pause button stops the simulated time (in the env and on the page), play goes on
      viewer._later(viewer._toggle_pause)
      _wait(lambda: viewer.t > 0.2, what="the sim to run")
      page.get_by_role("button", name="Pause").dispatch_event("click")
      _wait(lambda: viewer.ctl.paused, what="the pause")
      time.sleep(0.5)
      t0 = viewer.t
      _wait(lambda: _field(page, "Sim time (s)").input_value() == f"{t0:.2f}", what="the page's clock")
      time.sleep(1.0)
      assert viewer.t == t0 and _field(page, "Sim time (s)").input_value() == f"{t0:.2f}"
      page.get_by_role("button", name="Play").dispatch_event("click")
      _wait(lambda: viewer.t > t0 + 0.1, what="the sim to go on")
      browser.close()
  finally:
    viewer.stop()
    loop.join(timeout=10)
    server.stop()
