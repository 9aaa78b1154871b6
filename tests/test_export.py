"""catwarp export and the MuJoCo C player: ONNX against torch, the sidecar, the observation that
MuJoCo C computes against MuJoCo-Warp's on the same state, and the kept walking policy in MuJoCo C."""

import dataclasses
import json

import mujoco
import numpy as np
import pytest
import torch

from catwarp.cli import main
from catwarp.evaluate import env_and_policy_from_checkpoint
from catwarp.export import Sidecar, export, sidecar
from catwarp.sim2sim import MujocoPlayer, OnnxPolicy, Variant, play
from tests.helpers import WALKING_G1


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
  out = tmp_path_factory.mktemp("export")
  return export(str(WALKING_G1), out)


def test_onnx_matches_torch_with_the_normaliser_folded_in(exported):
  model, _ = exported
  _, policy = env_and_policy_from_checkpoint(str(WALKING_G1), 1, "cpu")
  x = np.random.default_rng(0).normal(size=(256, policy.num_obs)).astype(np.float32) * 3.0  # past the clip too
  x[:3] = 0.0
  onnx_actions = np.stack([OnnxPolicy(model)(row) for row in x[:8]])
  import onnxruntime as ort

  batched = ort.InferenceSession(str(model)).run(["actions"], {"obs": x})[0]
  with torch.no_grad():
    want = policy.mu(torch.from_numpy(x)).numpy()
  np.testing.assert_allclose(batched, want, atol=1e-5)
  np.testing.assert_allclose(onnx_actions, want[:8], atol=1e-5)


def test_the_sidecar_holds_the_layout_and_round_trips(exported):
  model, side_path = exported
  side = Sidecar.load(side_path)
  raw = json.loads(side_path.read_text())
  assert side.raw == raw and raw["task"] == "g1-flat" and raw["robot"] == "g1"
  env, _ = env_and_policy_from_checkpoint(str(WALKING_G1), 1, "cpu")
  task, mjm = env.task, env.mjm
  blocks = raw["observation"]["blocks"]
  assert [b["name"] for b in blocks] == [t.name for t in task.obs_layout.terms]
  assert [b["offset"] for b in blocks] == [task.obs_layout.offset(t.name) for t in task.obs_layout.terms]
  assert raw["observation"]["size"] == task.num_obs == 49
  assert raw["actions"]["joints"] == list(task.joints) and raw["actions"]["scale"] == task.action_scale
  for j, q0 in raw["actions"]["default_pose"].items():
    assert q0 == pytest.approx(mjm.key_qpos[0, mjm.jnt_qposadr[mjm.joint(j).id]])
  assert set(raw["robot_joints"]) >= set(raw["actions"]["joints"]) and len(raw["robot_joints"]) == 29
  driven = [a for a in raw["actuators"] if a["action_index"] is not None]
  assert sorted(a["action_index"] for a in driven) == list(range(12)) and all(
    a["kp"] > 0 and a["kd"] > 0 for a in driven
  )
  assert raw["timing"] == {"timestep_s": 0.005, "decimation": 4, "control_period_s": 0.02, "episode_length_s": 20.0}
  assert raw["gait"]["phase_offsets"] == [0.0, 0.5] and raw["commands"]["lo"] == [-0.5, -0.3, -0.5]
  assert raw["onnx"]["symmetrised"] is False  # the actor as trained
  assert raw["onnx"]["file"] == model.name
  assert raw["versions"]["mujoco"] == mujoco.__version__ and raw["versions"]["example_robot_data"]
  payload = torch.load(WALKING_G1, map_location="cpu", weights_only=False)
  assert raw["checkpoint"]["iteration"] == payload["iteration"]
  assert raw["checkpoint"]["provenance"] is None  # the kept policy predates the records
  records = [{"from_iteration": 0, "to_iteration": 9, "device": "cpu", "ranks": 1, "source": None}]
  assert sidecar(env, {**payload, "provenance": records}, "x")["checkpoint"]["provenance"] == records


def test_a_bad_sidecar_or_another_policy_is_refused(exported, tmp_path):
  model, side_path = exported
  raw = json.loads(side_path.read_text())
  (tmp_path / "broken.json").write_text("{")
  with pytest.raises(ValueError, match="--sidecar .*not a readable sidecar"):
    Sidecar.load(tmp_path / "broken.json")
  raw["observation"]["size"] = 50
  (tmp_path / "sizes.json").write_text(json.dumps(raw))
  with pytest.raises(ValueError, match="do not add up"):
    Sidecar.load(tmp_path / "sizes.json")
  other = tmp_path / "other.onnx"
  other.write_bytes(model.read_bytes() + b"\0")
  with pytest.raises(ValueError, match="is not the policy its sidecar describes"):
    Sidecar.load(side_path).check_policy(other)


def test_export_for_another_task_describes_that_task_with_the_same_actor(exported, tmp_path, capsys):
  """--task g1-rough: the g1-flat walker's actor, unchanged, with g1-rough's sidecar (its default
  terrain, which the MuJoCo player builds its tiles from); a task the actor does not fit, or none
  known, is refused with one line naming --task."""
  from catwarp.terrain import TerrainConfig

  flat_model, flat_side = exported
  model, side_path = export(str(WALKING_G1), tmp_path / "rough", task="g1-rough")
  raw, flat = json.loads(side_path.read_text()), json.loads(flat_side.read_text())
  assert raw["task"] == "g1-rough" and raw["checkpoint"]["task"] == flat["checkpoint"]["task"] == "g1-flat"
  default = TerrainConfig(fine_kinds=("stairs_down", "stairs_up"))  # g1-rough's: the stairs at 0.05 m cells
  assert raw["task_config"]["terrain"] == json.loads(json.dumps(dataclasses.asdict(default)))
  assert raw["observation"] == flat["observation"] and raw["actions"] == flat["actions"]
  assert raw["onnx"]["sha256"] == flat["onnx"]["sha256"]  # the same actor, byte for byte
  player = MujocoPlayer(Sidecar.load(side_path), OnnxPolicy(model))
  assert player.grid is not None and player.grid.ntile == 70
  stairs = np.isin(np.array(player.grid.cfg.kinds)[np.arange(70) % player.grid.ncol], ["stairs_down", "stairs_up"])
  assert (player.grid.tile_nvert[stairs] == 161).all() and (player.grid.tile_nvert[~stairs] == 81).all()
  player.set_tile("perlin:1")
  assert main(["export", "--checkpoint", str(WALKING_G1), "--out", str(tmp_path / "x"), "--task", "h1-flat"]) == 2
  assert "--task must be one of" in capsys.readouterr().err
  assert main(["export", "--checkpoint", str(WALKING_G1), "--out", str(tmp_path / "y"), "--task", "solo12-flat"]) == 2
  assert "--task solo12-flat: a g1-flat policy does not fit it" in capsys.readouterr().err
  assert not (tmp_path / "x" / "policy.json").exists() and not (tmp_path / "y" / "policy.json").exists()


def _same_state(env, player, w=0):
  """Put MuJoCo-Warp world w's state into the player's MjData and clock."""
  d = player.data
  d.qpos[:] = env.d.qpos.numpy()[w]
  d.qvel[:] = env.d.qvel.numpy()[w]
  mujoco.mj_forward(player.mjm, d)
  player.phase = float(env.task.phase.numpy()[w])
  player.last_action = env.last_actions.numpy()[w].astype(np.float64)
  player.command = env.task.command.numpy()[w].astype(np.float64)


@pytest.mark.parametrize("task_name", ["g1-flat", "solo12-flat", "g1-rough", "g1-flat+lin_vel", "g1-rough+lin_vel"])
def test_the_observation_in_mujoco_c_is_mujoco_warps(task_name, tmp_path):
  """On the same state, the observation MuJoCo C's player computes is the one MuJoCo-Warp's
  kernels wrote (g1-rough's actor is blind, its height scan the critic's: compared noise-free;
  with --velocity.actor-lin-vel it reads the base's velocity as well)."""
  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.tasks import make_task, task_entry
  from catwarp.terrain import TerrainConfig
  from tests.helpers import SMALL

  task_name, _, extra = task_name.partition("+")
  sections = {"terrain": TerrainConfig(kinds=("slope", "stairs_up"), **SMALL)} if task_name == "g1-rough" else {}
  if extra:
    sections["velocity"] = dataclasses.replace(task_entry(task_name).config().velocity, actor_lin_vel=True)
  env = Env(make_task(task_name, **sections), EnvConfig(nworld=2, device="cpu"))
  stored = {name: dataclasses.asdict(v) for name, v in sections.items()}
  side = Sidecar(sidecar(env, {"task": task_name, "config": stored}, "none"))
  player = MujocoPlayer(side, policy=None)
  assert player.mjm.ngeom == env.mjm.ngeom
  np.testing.assert_array_equal(player.mjm.hfield_data, env.mjm.hfield_data)  # the same terrain
  rng = np.random.default_rng(1)
  for _ in range(6):  # a moving state: random actions
    env.step(torch.from_numpy(rng.normal(0, 0.5, (2, env.task.num_actions)).astype(np.float32)))
  clean = env.critic_obs.numpy()[:, : env.task.num_obs]  # the actor's inputs before any noise
  if extra:  # the block is there and moving (on the terrain: the critic's privileged v_base)
    cols = env.task.obs_layout["lin_vel"]
    assert [b["name"] for b in side.raw["observation"]["blocks"]][-1] == "lin_vel"
    assert np.abs(clean[:, cols]).max() > 0.05
    if task_name == "g1-rough":
      np.testing.assert_allclose(clean[:, cols], env.critic_obs.numpy()[:, env.task.critic_layout["base_lin_vel"]])
  for w in range(2):
    _same_state(env, player, w)
    np.testing.assert_allclose(player.observe(), clean[w], atol=1e-5)


def test_the_walking_policy_walks_in_mujoco_c(exported):
  model, side_path = exported
  player = MujocoPlayer(Sidecar.load(side_path), OnnxPolicy(model))
  r = play(player, (0.5, 0.0, 0.0), 4.0)
  assert not r["fell"] and abs(r["mean_velocity"][0] - 0.5) < 0.1 and abs(r["mean_velocity"][1]) < 0.1
  fine = MujocoPlayer(Sidecar.load(side_path), OnnxPolicy(model), Variant(timestep=0.001))
  assert fine.decimation == 20 and fine.mjm.opt.timestep == 0.001
  from catwarp.robots.g1 import G1

  assert G1.build_model(G1.options()).opt.timestep == 0.005  # the robot's cached model is left as it was
  r = play(fine, (0.5, 0.0, 0.0), 4.0)
  assert not r["fell"] and abs(r["mean_velocity"][0] - 0.5) < 0.1
  meshes = MujocoPlayer(Sidecar.load(side_path), OnnxPolicy(model), Variant(collision="meshes"))
  assert mujoco.mjtGeom.mjGEOM_MESH in meshes.mjm.geom_type and meshes.body_geoms.sum() == 28
  r = play(meshes, (0.5, 0.0, 0.0), 4.0)
  assert not r["fell"] and abs(r["mean_velocity"][0] - 0.5) < 0.1 and r["body_contact_s"] == 0.0
  for player in (meshes, fine):  # sunk 0.3 m: shins and knees in the floor count, the feet alone did not
    player.reset()
    player.data.qpos[2] -= 0.3
    player.step()
    assert player.body_contact_s == pytest.approx(player.control_period)


@pytest.mark.parametrize("task_name", ["g1-flat", "solo12-flat", "g1-box"])
def test_a_heavier_base_is_a_share_of_the_robots_own_mass(task_name):
  """--base-mass-fraction adds that share of the whole robot's mass to the base, whatever its size,
  beside --base-mass-add's kilograms, the robot's alone (g1-box's two 27 kg pillars and box are not
  the robot's); a base left at or below 0 kg is refused."""
  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.sim2sim import build_model
  from catwarp.tasks import make_task

  env = Env(make_task(task_name), EnvConfig(nworld=1, device="cpu"))
  side = Sidecar(sidecar(env, {"task": task_name, "config": {}}, "none"))
  nominal, _, task = build_model(side)
  base = nominal.body(task.description.base_body).id
  robot = [b for b in range(nominal.nbody) if nominal.body_rootid[b] == base]  # the base's kinematic tree
  whole = nominal.body_mass[robot].sum()
  assert 30 < whole < 36 if task_name.startswith("g1") else 2 < whole < 3  # the G1's 33.3 kg, Solo-12's 2.5 kg
  heavy, _, _ = build_model(side, Variant(base_mass_fraction=0.15, base_mass_add=0.25))
  assert heavy.body_mass[base] == pytest.approx(nominal.body_mass[base] + 0.15 * whole + 0.25, rel=1e-9)
  others = np.arange(nominal.nbody) != base
  np.testing.assert_array_equal(heavy.body_mass[others], nominal.body_mass[others])
  assert Variant(base_mass_fraction=0.15).label() == "as trained, base +15 % of the robot's mass"
  with pytest.raises(ValueError, match="leave the base at"):
    build_model(side, Variant(base_mass_fraction=-nominal.body_mass[base] / whole))
  with pytest.raises(ValueError, match="--base-mass-fraction must be finite"):
    Variant(base_mass_fraction=float("nan")).validate()


def test_mujoco_warp_steps_the_mesh_collider_model_and_a_box_task_refuses_it():
  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.robots.g1 import G1Options
  from catwarp.tasks import make_task

  env = Env(make_task("g1-flat", robot=G1Options(collision="meshes")), EnvConfig(nworld=2, device="cpu"))
  assert mujoco.mjtGeom.mjGEOM_MESH in env.mjm.geom_type
  rng = np.random.default_rng(0)
  for _ in range(10):
    env.step(torch.from_numpy(rng.normal(0, 0.5, (2, env.task.num_actions)).astype(np.float32)))
  assert np.isfinite(env.d.qpos.numpy()).all() and (env.d.qpos.numpy()[:, 2] > 0.5).all()
  with pytest.raises(ValueError, match="--robot.collision must be primitives for a box task"):
    make_task("g1-box", robot=dataclasses.replace(G1Options(), collision="meshes"))


def test_export_and_play_on_the_command_line(tmp_path, capsys):
  assert main(["export", "--checkpoint", str(WALKING_G1), "--out", str(tmp_path)]) == 0
  capsys.readouterr()
  assert main(["play", "--policy", str(tmp_path / "policy.onnx"), "--seconds", "1", "--command", "0.3", "0", "0"]) == 0
  out = json.loads(capsys.readouterr().out)
  assert out["backend"] == "mujoco" and out["decimation"] == 4 and out["fell"] is False
  for args, message in [
    (["--policy", str(tmp_path / "none.onnx")], "--policy"),
    (["--policy", str(tmp_path / "policy.onnx"), "--timestep", "0.003"], "--timestep 0.003 does not divide"),
    (["--policy", str(tmp_path / "policy.onnx"), "--seconds", "-1"], "--seconds must be a finite number > 0"),
    (["--policy", str(tmp_path / "policy.onnx"), "--friction-scale", "0"], "--friction-scale must be"),
    (["--policy", str(tmp_path / "policy.onnx"), "--backend", "isaac"], "--backend must be mujoco"),
    (["--policy", str(tmp_path / "policy.onnx"), "--collision", "hulls"], "--collision must be one of primitives"),
    (
      ["--policy", str(tmp_path / "policy.onnx"), "--base-mass-fraction", "-0.5"],
      "--base-mass-fraction leave the base",
    ),
    (
      ["--policy", str(tmp_path / "policy.onnx"), "--tile", "slope:1"],
      "--tile slope:1: the policy's task (g1-flat) has no terrain",
    ),
  ]:
    assert main(["play", *args]) == 2
    assert message in capsys.readouterr().err
  assert main(["export", "--checkpoint", str(tmp_path / "none.pt")]) == 2
  assert main(["play", "--policy", str(tmp_path / "policy.onnx"), "--video", str(tmp_path / "v.avi")]) == 2
  assert "--video" in capsys.readouterr().err and not (tmp_path / "v.avi").exists()
  assert (
    main(
      ["play", "--policy", str(tmp_path / "policy.onnx"), "--video", str(tmp_path / "v.gif"), "--video-size", "8", "8"]
    )
    == 2
  )
  assert "--video-size must be" in capsys.readouterr().err


def test_play_renders_a_video_offscreen(tmp_path, capsys):
  import ctypes.util

  from PIL import Image

  assert main(["export", "--checkpoint", str(WALKING_G1), "--out", str(tmp_path)]) == 0
  video = tmp_path / "walk.gif"
  code = main(
    ["play", "--policy", str(tmp_path / "policy.onnx"), "--seconds", "0.4", "--video", str(video), "--video-colliders"]
  )
  err = capsys.readouterr().err
  if code != 0 and "offscreen rendering failed" in err and ctypes.util.find_library("EGL") is None:
    pytest.skip("no EGL library for MuJoCo's offscreen renderer (Debian: libegl1, which chromium pulls in)")
  assert code == 0, err
  im = Image.open(video)
  assert im.size == (480, 360) and im.n_frames == 10  # 0.4 s at 25 frames per second
  frame = np.asarray(im.convert("RGB"), np.int16)
  assert frame.std() > 5  # a scene, not a blank image


def test_terrain_in_mujoco_c_the_ground_by_rays_and_the_spawn_as_in_mujoco_warp():
  """On g1-rough's tiles the player's ray casts meet MuJoCo-Warp's ground query at the heightfield
  vertices (where MuJoCo's triangles and the query's bilinear patches agree), a world spawned by
  MuJoCo-Warp's reset stands where the player's reset puts it, and --tile names a tile."""
  import warp as wp

  from catwarp.config import EnvConfig
  from catwarp.env import Env
  from catwarp.kernels.ground import ground_height_kernel
  from catwarp.tasks import make_task
  from catwarp.terrain import TerrainConfig
  from tests.helpers import SMALL

  terrain = TerrainConfig(kinds=("slope", "stairs_up", "perlin"), **SMALL)
  env = Env(make_task("g1-rough", terrain=terrain), EnvConfig(nworld=3, device="cpu"))
  side = Sidecar(sidecar(env, {"task": "g1-rough", "config": {"terrain": dataclasses.asdict(terrain)}}, "none"))
  player = MujocoPlayer(side, policy=None)
  grid = player.grid
  rng = np.random.default_rng(0)
  tiles = rng.integers(0, grid.ntile, 40)
  n = grid.tile_nvert[tiles][:, None]
  cells = rng.integers(1, n - 1, (40, 2))  # interior vertices: no tile edge
  xy = (
    grid.origin
    + grid.cfg.tile_size * np.stack([tiles % grid.ncol, tiles // grid.ncol], 1)
    + cells * grid.cfg.tile_size / (n - 1)
  )
  heights = wp.zeros(40, dtype=float, device="cpu")
  wp.launch(ground_height_kernel, 40, inputs=[env.task.ground, wp.array(xy.astype(np.float32), dtype=wp.vec2)],
            outputs=[heights], device="cpu")  # fmt: skip
  rays = np.array([player.ground_below(p) for p in xy])
  assert np.ptp(rays) > 0.05  # the terrain is not flat there
  np.testing.assert_allclose(rays, heights.numpy(), atol=1e-4)
  origins, qpos = env.task.spawn_origin.numpy(), env.d.qpos.numpy()
  for w in range(3):
    player.spawn = origins[w].astype(np.float64)
    player.reset()
    np.testing.assert_allclose(player.data.qpos[:3], qpos[w, :3], atol=1e-4)
  player.set_tile("stairs_up:2")
  np.testing.assert_allclose(player.spawn, grid.tile_centres()[2 * grid.ncol + 1])
  for bad in ("stairs_up:3", "ice:0", "slope"):
    with pytest.raises(ValueError, match=f"--tile {bad}: name KIND:LEVEL"):
      player.set_tile(bad)


def test_nominal_turns_a_terrain_tasks_pushes_randomisation_and_noise_off():
  from catwarp.sim2sim import nominal
  from catwarp.tasks import task_entry

  rough = task_entry("g1-rough").config()
  assert rough.pushes.mode != "off" and rough.randomize.enabled and rough.observation.noise  # trained with them
  n = nominal(rough)
  assert n.pushes.mode == "off" and not n.randomize.enabled and not n.observation.noise
  assert n.terrain == rough.terrain and n.curriculum == rough.curriculum  # the rest as it was
  flat = task_entry("g1-flat").config()
  assert nominal(flat) is flat


def test_the_tracker_judges_a_fall_by_the_height_above_the_ground():
  from catwarp.sim2sim import Tracker

  up = np.array([[0.0, 0.0, 0.6, 1.0, 0.0, 0.0, 0.0]] * 2)  # upright, base 0.6 m up
  t = Tracker(np.zeros((2, 3)), fall_height=0.35)
  t.add(up, np.zeros((2, 6)), ground=np.array([0.0, 0.3]))  # world 1 stands on a 0.3 m step: 0.3 m above it
  assert t.fell.tolist() == [False, True]
  t = Tracker(np.zeros((1, 3)), fall_height=0.35)
  t.add(up[:1] - [0, 0, 0.7, 0, 0, 0, 0], np.zeros((1, 6)), ground=-0.5)  # 0.4 m above a ground below z = 0
  assert not t.fell[0]


@pytest.mark.slow
def test_play_in_mujocos_viewer_under_xvfb_and_a_clear_error_without_a_display(tmp_path, monkeypatch, capsys):
  """--viewer: MuJoCo's native window, paced to real time, and the process exits cleanly (its window
  thread is waited for: left running it crashed the interpreter's exit under Xvfb); without a
  display, one line naming --viewer."""
  import shutil
  import subprocess
  import sys
  import time

  assert main(["export", "--checkpoint", str(WALKING_G1), "--out", str(tmp_path)]) == 0
  capsys.readouterr()
  monkeypatch.delenv("DISPLAY", raising=False)
  monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
  assert main(["play", "--policy", str(tmp_path / "policy.onnx"), "--viewer"]) == 2
  assert "--viewer needs a display" in capsys.readouterr().err
  if shutil.which("xvfb-run") is None:
    pytest.skip("no xvfb-run for a virtual display (Debian: xvfb, which .ci/run installs)")
  t0 = time.perf_counter()
  cmd = ["xvfb-run", "-a", sys.executable, "-m", "catwarp.cli", "play", "--policy", str(tmp_path / "policy.onnx"),
         "--seconds", "1.5", "--viewer"]  # fmt: skip
  proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
  assert proc.returncode == 0, proc.stderr[-2000:]
  out = json.loads(proc.stdout[proc.stdout.index("{") :])
  assert out["simulated_s"] == pytest.approx(1.5) and out["fell"] is False
  assert time.perf_counter() - t0 >= 1.5  # paced to real time, not run flat out


def test_a_symmetrised_export_is_the_symmetrised_actor_and_mirrors_exactly(tmp_path):
  """catwarp export --symmetrize: onnxruntime gives (mu(s) + M_a mu(M_s s)) / 2 of the torch actor
  (symmetry.Symmetrised, what eval --symmetrize acts with), its output mirrors exactly (f(M_s s) =
  M_a f(s)) and the sidecar says it is symmetrised; the plain export's does not."""
  import onnxruntime as ort

  from catwarp.symmetry import Symmetrised

  assert main(["export", "--checkpoint", str(WALKING_G1), "--out", str(tmp_path), "--symmetrize"]) == 0
  env, sym = env_and_policy_from_checkpoint(str(WALKING_G1), 1, "cpu", symmetrize=True)
  assert isinstance(sym, Symmetrised)
  x = np.random.default_rng(1).normal(size=(64, env.task.num_obs)).astype(np.float32) * 2.0
  run = ort.InferenceSession(str(tmp_path / "policy.onnx")).run
  got = run(["actions"], {"obs": x})[0]
  m = sym.mirror
  with torch.no_grad():
    np.testing.assert_allclose(got, sym.mu(torch.from_numpy(x)).numpy(), atol=1e-5)
    mirrored = run(["actions"], {"obs": m.obs(torch.from_numpy(x)).numpy()})[0]
    np.testing.assert_allclose(mirrored, m.act(torch.from_numpy(got)).numpy(), atol=1e-5)
    assert np.abs(got - sym.policy.mu(torch.from_numpy(x)).numpy()).max() > 1e-3  # not the raw actor
  raw = json.loads((tmp_path / "policy.json").read_text())
  assert raw["onnx"]["symmetrised"] is True
  Sidecar.load(tmp_path / "policy.json").check_policy(tmp_path / "policy.onnx")
