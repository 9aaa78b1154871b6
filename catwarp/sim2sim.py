"""Sim-to-sim: an exported policy (catwarp/export.py's ONNX file and sidecar) run in MuJoCo C, on
the CPU, one world, with onnxruntime: no Warp launch, and the policy never in torch (the task
registry imports torch; only the tracker's base-velocity helper, shared with the suite, runs it).

`MujocoPlayer` rebuilds the task's robot model from the sidecar (the task and its stored config,
through the robot package), optionally as a variant (another physics timestep with the decimation
that keeps the control period, the robot package's collision meshes instead of the fitted
primitives, a friction scale, a heavier base), computes the observation itself
block by block from MjData as the sidecar lays it out, and applies the actions as the sidecar says
(PD targets q_0 + scale * clip(a)). `Tracker` turns a rollout's base states into the tracking
figures the report compares with MuJoCo-Warp's.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import pathlib

import mujoco
import numpy as np

from catwarp.export import Sidecar


@dataclasses.dataclass(frozen=True)
class Variant:
  """How the MuJoCo C model differs from the trained one."""

  timestep: float | None = None
  """Physics timestep, s (None: the trained one); the decimation follows so the control period holds."""
  friction_scale: float = 1.0
  """Every geom's sliding friction times this."""
  base_mass_add: float = 0.0
  """kg added to the base body."""
  collision: str = "primitives"
  """The robot's colliders (robots/spec.py's SimOptions.collision): `primitives` as trained, or
  `meshes`, the robot package's collision geometry."""

  def validate(self) -> None:
    from catwarp.robots.spec import COLLISIONS

    if self.collision not in COLLISIONS:
      raise ValueError(f"--collision must be one of {', '.join(COLLISIONS)}, got {self.collision!r}")
    if self.timestep is not None and not (math.isfinite(self.timestep) and self.timestep > 0):
      raise ValueError(f"--timestep must be a finite number > 0 s, got {self.timestep}")
    if not (math.isfinite(self.friction_scale) and self.friction_scale > 0):
      raise ValueError(f"--friction-scale must be a finite number > 0, got {self.friction_scale}")
    if not math.isfinite(self.base_mass_add):
      raise ValueError(f"--base-mass-add must be finite, got {self.base_mass_add}")

  def label(self) -> str:
    parts = [f"dt {1e3 * self.timestep:g} ms" if self.timestep else "as trained"]
    if self.collision != "primitives":
      parts.append(f"{self.collision} colliders")
    if self.friction_scale != 1.0:
      parts.append(f"friction x{self.friction_scale:g}")
    if self.base_mass_add:
      parts.append(f"base {self.base_mass_add:+g} kg")
    return ", ".join(parts)


def build_model(side: Sidecar, variant: Variant = Variant()) -> tuple[mujoco.MjModel, int]:
  """(the MuJoCo model of the sidecar's task under `variant`, the decimation)."""
  from catwarp.tasks import task_entry

  raw = side.raw
  entry = task_entry(raw["task"])
  robot = {"robot": {"collision": variant.collision}} if variant.collision != "primitives" else {}
  task = entry.build(entry.config_from_dict(raw["task_config"], **robot))
  mjm = copy.deepcopy(task.build_model())  # robots cache their models: a variant edits its own copy
  period = float(raw["timing"]["control_period_s"])
  decimation = int(raw["timing"]["decimation"])
  if variant.timestep is not None:
    decimation = max(1, int(round(period / variant.timestep)))
    if abs(decimation * variant.timestep - period) > 1e-9:
      raise ValueError(f"--timestep {variant.timestep} does not divide the control period {period} s")
    mjm.opt.timestep = variant.timestep
  mjm.geom_friction[:, 0] *= variant.friction_scale
  if variant.base_mass_add:
    base = mjm.body(task.description.base_body).id
    mjm.body_mass[base] += variant.base_mass_add
  return mjm, decimation


class OnnxPolicy:
  """The exported actor: obs (nobs,) float32 -> actions (na,)."""

  def __init__(self, path: str | pathlib.Path):
    import onnxruntime as ort

    path = pathlib.Path(path)
    if not path.is_file():
      raise ValueError(f"--policy {path}: no such file")
    try:
      self.session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime's own error types
      raise ValueError(f"--policy {path}: not a readable ONNX model ({type(e).__name__})") from None

  def __call__(self, obs: np.ndarray) -> np.ndarray:
    return self.session.run(["actions"], {"obs": obs[None].astype(np.float32)})[0][0]


class MujocoPlayer:
  """One MuJoCo C world stepped by an exported policy."""

  BLOCKS = ("q", "qdot", "last_action", "ang_vel", "gravity", "phase", "command")

  def __init__(self, side: Sidecar, policy, variant: Variant = Variant()):
    variant.validate()
    self.side, self.policy, self.variant = side, policy, variant
    raw = side.raw
    unknown = [b["name"] for b in raw["observation"]["blocks"] if b["name"] not in self.BLOCKS]
    if unknown:
      raise ValueError(
        f"the MuJoCo player computes {', '.join(self.BLOCKS)}; this policy also reads {', '.join(unknown)}"
      )
    self.mjm, self.decimation = build_model(side, variant)
    self.data = mujoco.MjData(self.mjm)
    m, act = self.mjm, raw["actions"]
    self.joints = act["joints"]
    self.qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in self.joints])
    self.dadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in self.joints])
    self.q0 = np.array([act["default_pose"][j] for j in self.joints])
    self.scale, self.clip = float(act["scale"]), float(act["clip"])
    self.default_ctrl = np.array([a["default_target"] for a in raw["actuators"]])
    self.act_ids = np.array([m.actuator(a["name"]).id for a in raw["actuators"] if a["action_index"] is not None])
    self.act_index = np.array([a["action_index"] for a in raw["actuators"] if a["action_index"] is not None])
    gait = raw.get("gait") or {"period_s": 1.0, "phase_offsets": []}
    self.phase_step = float(raw["timing"]["control_period_s"]) / float(gait["period_s"])
    self.phase_offsets = np.asarray(gait["phase_offsets"], np.float64)
    self.blocks = [(b["name"], b["offset"], b["size"], b["scale"]) for b in raw["observation"]["blocks"]]
    self.nobs = int(raw["observation"]["size"])
    from catwarp.robots.spec import ROBOT_GROUP

    self.body_geoms = np.array(
      [m.geom_group[g] == ROBOT_GROUP and "_foot_" not in m.geom(g).name for g in range(m.ngeom)]
    )
    """(ngeom,) the robot's colliders other than its feet: what a collider variant changes."""
    self.command = np.zeros(3)
    self.reset()

  @property
  def control_period(self) -> float:
    return float(self.side.raw["timing"]["control_period_s"])

  def reset(self, command=(0.0, 0.0, 0.0), phase: float = 0.0) -> None:
    """The keyframe (the trained robot's stand), phase `phase`, no last action, `command`."""
    mujoco.mj_resetDataKeyframe(self.mjm, self.data, 0)
    mujoco.mj_forward(self.mjm, self.data)
    self.phase = float(phase)
    self.last_action = np.zeros(len(self.joints))
    self.body_contact_s = 0.0
    self.command = np.asarray(command, np.float64)

  def observe(self) -> np.ndarray:
    """The policy's input, computed from MjData block by block as the sidecar lays it out."""
    d = self.data
    quat = d.qpos[3:7]
    gravity = np.zeros(3)
    mujoco.mju_rotVecQuat(gravity, np.array([0.0, 0.0, -1.0]), np.array([quat[0], -quat[1], -quat[2], -quat[3]]))
    phi = 2 * np.pi * (self.phase + self.phase_offsets)
    values = {
      "q": d.qpos[self.qadr] - self.q0, "qdot": d.qvel[self.dadr], "last_action": self.last_action,
      "ang_vel": d.qvel[3:6], "gravity": gravity, "phase": np.stack([np.cos(phi), np.sin(phi)], 1).ravel(),
      "command": self.command,
    }  # fmt: skip
    obs = np.zeros(self.nobs, np.float32)
    for name, off, size, scale in self.blocks:
      obs[off : off + size] = scale * np.asarray(values[name])[:size]
    return obs

  def step(self) -> np.ndarray:
    """One control period: the policy on the current observation, then `decimation` physics steps."""
    a = np.clip(self.policy(self.observe()), -self.clip, self.clip)
    ctrl = self.default_ctrl.copy()
    ctrl[self.act_ids] += self.scale * a[self.act_index]
    self.data.ctrl[:] = ctrl
    d = self.data
    for _ in range(self.decimation):
      mujoco.mj_step(self.mjm, d)
      if d.ncon and self.body_geoms[d.contact.geom[: d.ncon]].any():
        self.body_contact_s += self.mjm.opt.timestep
    self.phase = (self.phase + self.phase_step) % 1.0
    self.last_action = a
    return a

  def base_state(self) -> tuple[np.ndarray, np.ndarray]:
    return self.data.qpos[:7].copy(), self.data.qvel[:6].copy()


@dataclasses.dataclass
class Tracker:
  """Tracking figures of one or more worlds (k,) over a rollout: feed it each step's base state
  (qpos (k, 7), qvel (k, 6)). A world falls when its base drops below fall_height or tilts so
  that ^w g_z > fall_gravity_z (the task's terminations); its figures stop counting there."""

  command: np.ndarray
  """(k, 3) the commanded (v_x, v_y, w_z)."""
  fall_height: float = 0.35
  fall_gravity_z: float = -0.5
  settle_s: float = 1.0
  """The first seconds (the robot getting up to speed) are left out of the errors."""
  dt: float = 0.02

  def __post_init__(self):
    k = len(self.command)
    self.t, self.fell = 0.0, np.zeros(k, bool)
    self.err_lin, self.err_ang, self.vel, self.n = np.zeros(k), np.zeros(k), np.zeros((k, 3)), np.zeros(k)

  def add(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
    from catwarp.scene import quat_to_mat

    self.t += self.dt
    gz = -quat_to_mat(qpos[:, 3:7])[:, 2, 2]  # ^w g_z = R^T (0, 0, -1), its z
    self.fell |= (qpos[:, 2] < self.fall_height) | (gz > self.fall_gravity_z)
    if self.t <= self.settle_s:
      return
    import torch

    from catwarp.suite import base_velocity

    alive = ~self.fell
    lin, w_z = base_velocity(torch.from_numpy(qpos), torch.from_numpy(qvel))  # the suite's, on the host
    v = np.concatenate([lin.numpy()[:, :2], w_z.numpy()[:, None]], 1)
    self.err_lin += alive * np.linalg.norm(v[:, :2] - self.command[:, :2], axis=1)
    self.err_ang += alive * np.abs(v[:, 2] - self.command[:, 2])
    self.vel += alive[:, None] * v
    self.n += alive

  def result(self) -> list[dict]:
    n = np.maximum(self.n, 1)
    return [
      {
        "command": [float(x) for x in self.command[i]],
        "fell": bool(self.fell[i]),
        "v_xy_error": float(self.err_lin[i] / n[i]),
        "w_z_error": float(self.err_ang[i] / n[i]),
        "mean_velocity": [float(x) for x in self.vel[i] / n[i]],
      }  # fmt: skip
      for i in range(len(self.command))
    ]


def play(player: MujocoPlayer, command, seconds: float, push: float = 0.0, push_at_s: float | None = None,
         on_step=None) -> dict:  # fmt: skip
  """One rollout of `seconds` at `command`, with a horizontal push of `push` m/s along +y at push_at_s;
  its Tracker figures and `body_contact_s`, the time (until a fall) during which a collider of the robot
  other than its feet touched anything. on_step(player) after every control period (a video's frame)."""
  cfg = player.side.raw.get("task_config", {})
  loco = next((v for v in cfg.values() if isinstance(v, dict) and "fall_height" in v), {})
  tracker = Tracker(np.asarray([command], np.float64), loco.get("fall_height", 0.35), loco.get("fall_gravity_z", -0.5),
                    dt=player.control_period)  # fmt: skip
  player.reset(command)
  steps = int(round(seconds / player.control_period))
  push_step = None if push_at_s is None else int(round(push_at_s / player.control_period))
  contact = 0.0
  for k in range(steps):
    if k == push_step:
      player.data.qvel[1] += push
    player.step()
    qpos, qvel = player.base_state()
    tracker.add(qpos[None], qvel[None])
    if not tracker.fell[0]:
      contact = player.body_contact_s
    if on_step is not None:
      on_step(player)
  return {**tracker.result()[0], "body_contact_s": contact}


RENDER_SCRIPT = """
import sys, numpy as np, mujoco
from PIL import Image
model, traj, out, width, height, fps = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5]), float(sys.argv[6])
m = mujoco.MjModel.from_binary_path(model)
d = mujoco.MjData(m)
qpos = np.load(traj)
cam = mujoco.MjvCamera()
cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
cam.trackbodyid = 1
cam.distance, cam.elevation, cam.azimuth = 2.8, -15.0, 135.0
frames = []
with mujoco.Renderer(m, height, width) as r:
  for q in qpos:
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    r.update_scene(d, camera=cam)
    frames.append(r.render().copy())
if out.endswith(".gif"):
  ims = [Image.fromarray(f).quantize(colors=128) for f in frames]
  ims[0].save(out, save_all=True, append_images=ims[1:], duration=int(round(1000 / fps)), loop=0)
else:
  import imageio_ffmpeg
  w = imageio_ffmpeg.write_frames(out, (width, height), fps=fps)
  w.send(None)
  for f in frames:
    w.send(np.ascontiguousarray(f))
  w.close()
print(len(frames))
"""


def render_video(player: MujocoPlayer, qpos: np.ndarray, path: str | pathlib.Path, width: int = 480,
                 height: int = 360, fps: float = 25.0) -> int:  # fmt: skip
  """Render the rollout's states qpos (T, nq) of `player`'s model to `path` (.gif, or .mp4 with
  imageio-ffmpeg installed) at about `fps` frames per simulated second (every k-th policy step),
  with a camera that follows the base; offscreen through MuJoCo's
  renderer in a child process, whose GL backend (MUJOCO_GL, default egl) is chosen before MuJoCo
  loads. Returns the frame count."""
  import os
  import subprocess
  import sys
  import tempfile

  path = pathlib.Path(path)
  if path.suffix not in (".gif", ".mp4"):
    raise ValueError(f"--video {path}: name a .gif or an .mp4 file")
  if path.suffix == ".mp4":
    try:
      import imageio_ffmpeg  # noqa: F401
    except ImportError:
      raise ValueError(
        f"--video {path}: an .mp4 needs imageio-ffmpeg (pip install imageio-ffmpeg); a .gif does not"
      ) from None
  path.parent.mkdir(parents=True, exist_ok=True)
  with tempfile.TemporaryDirectory() as tmp:
    model, traj = pathlib.Path(tmp) / "model.mjb", pathlib.Path(tmp) / "qpos.npy"
    mujoco.mj_saveModel(player.mjm, str(model), None)
    stride = max(1, int(round(1.0 / (player.control_period * fps))))  # one frame per policy step at most
    np.save(traj, np.asarray(qpos)[::stride])
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    fps = 1.0 / (player.control_period * stride)
    proc = subprocess.run([sys.executable, "-c", RENDER_SCRIPT, str(model), str(traj), str(path), str(width), str(height),
                           str(fps)], capture_output=True, text=True, env=env)  # fmt: skip
  if proc.returncode != 0:
    last = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()][-1:] or ["no message"]
    raise ValueError(f"--video {path}: offscreen rendering failed ({last[0]}); set MUJOCO_GL to egl or osmesa")
  return int(proc.stdout.strip().splitlines()[-1])
