"""Sim-to-sim for box transport (g1-box, paper Sec. VI): an exported box policy in MuJoCo C.

`BoxPlayer` is the MuJoCo C player (catwarp/sim2sim.py) with the box task's scene and observation:
at a reset the box sits between the hands of the holding pose on the start pillar and the target
pillar stands `target_distance` away at `target_bearing` from the robot's heading (the trained half
circle's radius and straight behind by default), as tasks/box.py's reset puts them; the policy reads
v_B->T (rescaled as in Fig. 5 for a transport longer than the trained one), v_L->B, v_R->B and the
bearings of the box and the target, in the waist frame, computed here as kernels/box.py does.
`transport` runs one trial and judges it as tasks/box_eval.py does: a success once the box rests on
the target pillar (within at_target, slower than RESTING_SPEED) with the hands let go and the robot
standing; a fall; a drop (the box below drop_height).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from catwarp.sim2sim import MujocoPlayer, Tracker

RESTING_SPEED = 0.05
"""A box slower than this (m/s) rests (tasks/box_eval.py's)."""
BOX_BLOCKS = ("box_to_target", "left_hand_to_box", "right_hand_to_box", "heading_to_box", "heading_to_target")


def scaled_distance(d: float, d0: float, trained: float, keep_near: float, keep_far: float) -> float:
  """Fig. 5 (kernels/box.py's scaled_distance): the box-to-target distance d of a transport that
  started d0 away, mapped into [0, trained]; the last keep_near and first keep_far metres kept 1:1."""
  if d0 <= trained or d <= keep_near:
    return d
  if d >= d0 - keep_far:
    return d - (d0 - trained)
  return keep_near + (d - keep_near) * (trained - keep_far - keep_near) / (d0 - keep_far - keep_near)


def _yaw(q: np.ndarray) -> float:
  return math.atan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] ** 2 + q[3] ** 2))


def _to_waist(v: np.ndarray, yaw: float) -> np.ndarray:
  c, s = math.cos(yaw), math.sin(yaw)
  return np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]])


def _wrap(a: float) -> float:
  return math.atan2(math.sin(a), math.cos(a))


class BoxPlayer(MujocoPlayer):
  """One MuJoCo C world of a box-transport policy (a BoxTask's sidecar)."""

  BLOCKS = MujocoPlayer.BLOCKS + BOX_BLOCKS

  def setup_scene(self) -> None:
    """The box's joint, the hands' sites and sensors, the pillars, and where the box sits at a reset."""
    if not hasattr(self.task, "box_cfg"):
      raise ValueError(f"the box player needs a box-transport policy; this one is {self.side.raw['task']}")
    m, self.cfg = self.mjm, self.task.box_cfg
    box_joint = m.joint("box_joint").id
    self.box_qadr, self.box_dadr = int(m.jnt_qposadr[box_joint]), int(m.jnt_dofadr[box_joint])
    self.hand_sites = [m.site(f"{side_}_hand").id for side_ in ("left", "right")]
    self.hand_touch = [int(m.sensor_adr[m.sensor(f"{side_}_hand_touch").id]) for side_ in ("left", "right")]
    self.pillars = [int(m.body_mocapid[m.body(name).id]) for name in ("start_pillar", "target_pillar")]
    d = mujoco.MjData(m)  # the box's place at a reset, in the base's heading frame: between the hands
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_kinematics(m, d)
    self.hold = np.mean([d.site_xpos[s] for s in self.hand_sites], 0) - d.qpos[:3]
    self.target_distance, self.target_bearing = self.cfg.target_radius, math.pi

  def set_target(self, distance: float | None = None, bearing: float = math.pi) -> None:
    """From the next reset on, the target `distance` m (None: the trained radius) away at `bearing`
    rad from the robot's heading (pi: straight behind)."""
    if distance is not None and not (math.isfinite(distance) and distance > 0):
      raise ValueError(f"--target-distance must be a finite number > 0 m, got {distance}")
    if not math.isfinite(bearing):
      raise ValueError(f"--target-bearing must be finite, got {bearing}")
    self.target_distance = self.cfg.target_radius if distance is None else float(distance)
    self.target_bearing = float(bearing)

  def reset(self, command=(0.0, 0.0, 0.0), phase: float = 0.0) -> None:
    """The robot as MujocoPlayer.reset puts it, then the box on the start pillar between its hands
    (turned with the robot) and the target pillar where set_target says."""
    super().reset(command, phase)
    d, c = self.data, self.cfg
    yaw = _yaw(d.qpos[3:7])
    cy, sy = math.cos(yaw), math.sin(yaw)
    bx, by = d.qpos[0], d.qpos[1]
    h = self.hold
    box = np.array([bx + cy * h[0] - sy * h[1], by + sy * h[0] + cy * h[1], c.pillar_height + c.size / 2])
    bearing = yaw + self.target_bearing
    self.target = np.array([bx + self.target_distance * math.cos(bearing), by + self.target_distance * math.sin(bearing),
                            c.pillar_height + c.size / 2])  # fmt: skip
    d.mocap_pos[self.pillars[0]] = [box[0], box[1], c.pillar_height / 2]
    d.mocap_pos[self.pillars[1]] = [self.target[0], self.target[1], c.pillar_height / 2]
    a = self.box_qadr
    d.qpos[a : a + 3] = box
    d.qpos[a + 3 : a + 7] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    d.qvel[self.box_dadr : self.box_dadr + 6] = 0.0
    self.start_distance = float(np.linalg.norm(self.target - box))
    mujoco.mj_forward(self.mjm, d)

  @property
  def box_pos(self) -> np.ndarray:
    return self.data.qpos[self.box_qadr : self.box_qadr + 3].copy()

  def hand_forces(self) -> np.ndarray:
    """(2,) the hands' touch forces, N, left then right."""
    return self.data.sensordata[self.hand_touch].copy()

  def block_values(self) -> dict[str, np.ndarray]:
    values = super().block_values()
    d, c = self.data, self.cfg
    yaw = _yaw(d.qpos[3:7])
    box = self.box_pos
    bt = self.target - box
    dist = float(np.linalg.norm(bt))
    scale = (
      scaled_distance(dist, self.start_distance, c.trained_distance, c.keep_near, c.keep_far) / dist
      if dist > 1e-6
      else 1.0
    )
    to_box, to_target = box - d.qpos[:3], self.target - d.qpos[:3]
    values.update({
      "box_to_target": _to_waist(bt * scale, yaw),
      "left_hand_to_box": _to_waist(box - d.site_xpos[self.hand_sites[0]], yaw),
      "right_hand_to_box": _to_waist(box - d.site_xpos[self.hand_sites[1]], yaw),
      "heading_to_box": [_wrap(math.atan2(to_box[1], to_box[0]) - yaw)],
      "heading_to_target": [_wrap(math.atan2(to_target[1], to_target[0]) - yaw)],
    })  # fmt: skip
    return values


def transport(player: BoxPlayer, seconds: float, on_step=None, reset: bool = True) -> dict:
  """One box-transport trial of at most `seconds` from player.reset() (with `reset` False: from the
  player's state as it is, a scene set by hand): `success` (and when, `success_s`), `fell`,
  `dropped`, the final box-to-target distance, the start distance and the base's top-down path
  (every policy step). on_step(player) after every control period; a True return ends the trial."""
  c = player.cfg
  loco = player.side.raw.get("task_config", {}).get("locomotion", {})
  tracker = Tracker(np.zeros((1, 3)), loco.get("fall_height", 0.35), loco.get("fall_gravity_z", -0.5),
                    dt=player.control_period)  # fmt: skip
  if reset:
    player.reset()
  steps = int(round(seconds / player.control_period))
  success_s, dropped, path = None, False, []
  for k in range(steps):
    player.step()
    qpos, qvel = player.base_state()
    tracker.add(qpos[None], qvel[None])
    box = player.box_pos
    path.append([float(qpos[0]), float(qpos[1])])
    dropped = bool(box[2] < c.drop_height)
    if tracker.fell[0] or dropped:
      break
    speed = float(np.linalg.norm(player.data.qvel[player.box_dadr : player.box_dadr + 3]))
    rests = np.linalg.norm(box - player.target) < c.at_target and speed < RESTING_SPEED
    if rests and player.hand_forces().sum() < max(c.drop_force_lim, 1e-3):
      success_s = (k + 1) * player.control_period
      break
    if on_step is not None and on_step(player):
      break
  return {
    "success": success_s is not None, "success_s": success_s, "fell": bool(tracker.fell[0]) and not dropped,
    "dropped": dropped, "start_distance": player.start_distance,
    "final_box_to_target": float(np.linalg.norm(player.box_pos - player.target)), "simulated_s": tracker.t,
    "target": [float(x) for x in player.target], "path": path,
  }  # fmt: skip
