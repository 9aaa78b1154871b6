"""Evaluating a box-transport policy (paper Sec. VI): success rate, long transports (Fig. 5) and
waypoints (Fig. 6), from MuJoCo-Warp's state, the deterministic policy, one rollout per case.

A trial succeeds once the box rests on the target (its centre within --box.at-target of the
target's and still: under 5 cm/s), the hands have let go (touch forces under --box.drop-force-lim)
and the robot stands (no fall so far). A trial fails by a fall (the robot's) or a drop (the box
below --box.drop-height), or by running out of time.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import torch
import warp as wp

from catwarp.capabilities import Targeted

RESTING_SPEED = 0.05
"""A box slower than this (m/s) rests."""
TRACE_DT = 0.1
"""The recorded worlds' paths and traces keep one sample every this many seconds."""


@dataclasses.dataclass
class BoxCase:
  """One evaluation case: where the targets go, and which box."""

  name: str
  target_distance: float | None = None
  """Every target this far (m) behind the robot (bearing pi, or `bearings`); None: the training's
  half circle."""
  waypoints: tuple[tuple[float, float], ...] = ()
  """Targets (x, y) in the robot's start frame (m, x forward), visited in turn: the target moves to
  the next once the box is within switch_radius of it (Fig. 6); the last one is the drop-off."""
  box_size: float | None = None
  """The box's side (m); None: as trained."""
  grip_friction: float | None = None
  """The box's (the grip's) sliding friction in every world; None: --box.friction, whatever
  --box.grip-friction drew in training."""
  bearings: tuple[float, ...] = ()
  """The targets' bearings from the robot's heading (rad), world i's the (i mod len)-th, at
  target_distance (None: the trained radius); empty: as target_distance says."""
  switch_radius: float | None = None
  """Where a waypoint gives way to the next (m of the box from it); None: the task's
  --box.switch-radius, as its moving targets do in training."""


def _start_frames(env) -> tuple[np.ndarray, np.ndarray]:
  """(base xy (N, 2), heading (N,)) of every world after a reset."""
  q = wp.to_torch(env.d.qpos).cpu().numpy()
  yaw = np.arctan2(2 * (q[:, 3] * q[:, 6] + q[:, 4] * q[:, 5]), 1 - 2 * (q[:, 5] ** 2 + q[:, 6] ** 2))
  return q[:, :2].copy(), yaw


def _to_world(points: np.ndarray, base: np.ndarray, yaw: np.ndarray) -> np.ndarray:
  """Points (k, 2) of each world's start frame to world xy (N, k, 2)."""
  c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
  x, y = points[None, :, 0], points[None, :, 1]
  return np.stack([base[:, :1] + c * x - s * y, base[:, 1:] + s * x + c * y], -1)


@torch.no_grad()
def run_case(env, policy, case: BoxCase, duration_s: float, record: int = 8, recorder=None,
             per_world: bool = False) -> dict:  # fmt: skip
  """One rollout of every world of `env` (a BoxTask env, episodes longer than duration_s) under
  `case`; returns its figures and, for the first `record` worlds, every TRACE_DT: the top-down
  paths ("paths", "targets": (record, T, 2) base and target xy) and "trace": the box's height, its
  distance to the target (true and as the policy sees it, Fig. 5) and the base's speed over the
  ground, each (record, T), which say how a transport failed; None once a trial has ended (a fall
  or a drop ends its episode, and the world starts another). A `recorder`
  (catwarp.recording.Recorder) captures the reset state and every step. Besides success, falls and
  drops, "held_at_end" is the share of trials that end with the box still pressed by the hands and
  no success (it was never set down), "closest_median_m" the median of each trial's nearest
  box-to-target distance (on the last leg of waypoints), "placed_median_m" the median over the
  successes of the box-to-target distance at the step each succeeded (a box set down as soon as it
  is inside the zone lies near --box.at-target). After a success: "kept_on_target" is the
  share of the successes whose box is still at the target at the end, with the robot up (a robot
  that walks on may knock it off), "after_success_speed_mps" the median over the successes of
  the base's mean speed over the ground from the success to the end (a robot that stands: about
  0). With per_world, "per_world" holds every trial's outcome: success_s (None: no success), fell,
  dropped, held, closest_m, kept, placed_m and after_speed_mps (the last three None: no success)
  (nworld,)."""
  t0 = time.perf_counter()
  task, io, n = env.task, env.io, env.nworld
  cfg = task.box_cfg
  if case.waypoints:
    first = np.asarray(case.waypoints[0], np.float32)
    polar = np.tile([np.hypot(*first), np.arctan2(first[1], first[0])], (n, 1))
  elif case.bearings:
    radius = cfg.target_radius if case.target_distance is None else case.target_distance
    polar = np.stack([np.full(n, radius), np.asarray(case.bearings)[np.arange(n) % len(case.bearings)]], 1)
  elif case.target_distance is not None:
    polar = np.tile([case.target_distance, np.pi], (n, 1))
  else:
    polar = None  # the training's targets: on the half circle behind, at random
  task.set_targets(io, polar)
  env.set_progress(1.0)
  env.reset()
  base, yaw = _start_frames(env)
  if recorder is not None:
    recorder.capture()
  waypoints = _to_world(np.asarray(case.waypoints, np.float32), base, yaw) if case.waypoints else None
  leg = np.zeros(n, int)  # each world's current waypoint
  steps = int(round(duration_s / env.policy_dt))
  obs, done = env.view("obs"), env.view("done")
  qvel = wp.to_torch(env.d.qvel)
  alive = np.ones(n, bool)
  fell, dropped, success_s = np.zeros(n, bool), np.zeros(n, bool), np.full(n, np.nan)
  closest = np.full(n, np.inf)  # each trial's nearest box-to-target distance on its last leg, m
  placed = np.full(n, np.nan)  # each success's box-to-target distance at the step it succeeded, m
  after_sum, after_steps = np.zeros(n), np.zeros(n)  # the base's speed summed over the steps after a success
  r = min(record, n)
  paths = np.zeros((steps, r, 2), np.float32)
  targets = np.zeros((steps, r, 2), np.float32)
  trace = {key: np.zeros((steps, r), np.float32) for key in ("box_height", "distance", "seen_distance", "base_speed")}
  seen_cols = task.obs_layout["box_to_target"]
  dadr = task.scene.box_dadr
  switch = cfg.switch_radius if case.switch_radius is None else case.switch_radius
  for k in range(steps):
    env.step(policy.mu(obs))
    box, target = task.box_pos.numpy(), task.target_pos.numpy()
    force = task.hand_force.numpy().sum(1)
    speed = torch.linalg.vector_norm(qvel[:, dadr : dadr + 3], dim=1).cpu().numpy()
    ended = done.cpu().numpy().astype(bool) & alive
    drop = ended & task.box_dropped.numpy().astype(bool)
    dropped |= drop
    fell |= ended & ~drop & np.isnan(success_s)
    alive &= ~ended
    last_leg = waypoints is None or leg == len(case.waypoints) - 1
    to_target = np.linalg.norm(box - target, axis=1)
    closest = np.where(alive & last_leg, np.minimum(closest, to_target), closest)
    rests = (to_target < cfg.at_target) & (speed < RESTING_SPEED)
    done_now = alive & last_leg & rests & (force < max(cfg.drop_force_lim, 1e-3)) & np.isnan(success_s)
    success_s[done_now] = (k + 1) * env.policy_dt
    placed[done_now] = to_target[done_now]
    base_speed = torch.linalg.vector_norm(qvel[:, :2], dim=1).cpu().numpy()
    after = alive & ~np.isnan(success_s) & ~done_now
    after_sum[after] += base_speed[after]
    after_steps[after] += 1
    if waypoints is not None:  # the next waypoint once the box is near the current one
      near = alive & ~last_leg & (np.linalg.norm(box[:, :2] - target[:, :2], axis=1) < switch)
      if near.any():
        leg[near] += 1
        task.move_targets(io, waypoints[near, leg[near]], np.flatnonzero(near))
    if recorder is not None:
      recorder.capture()
    aimed = task.target_pos.numpy()[:r] if waypoints is not None else target[:r]  # after a waypoint's move
    paths[k] = wp.to_torch(env.d.qpos)[:r, :2].cpu().numpy()
    targets[k] = aimed[:, :2]
    trace["box_height"][k] = box[:r, 2]
    trace["distance"][k] = np.linalg.norm(aimed - box[:r], axis=1)
    trace["seen_distance"][k] = torch.linalg.vector_norm(obs[:r, seen_cols], dim=1).cpu().numpy()
    trace["base_speed"][k] = base_speed[:r]
    over = ~alive[:r]  # a trial ends with its first episode: what follows is the next episode's
    for x in (paths, targets, *trace.values()):
      x[k, over] = np.nan
  task.set_targets(io, None)
  every = max(1, round(TRACE_DT / env.policy_dt))  # the samples kept: the last step of each TRACE_DT

  def kept(x: np.ndarray) -> list:
    """Every `every`-th sample, (record, T, ...), to 1 mm; None after the trial's end."""
    x = np.round(x[every - 1 :: every].swapaxes(0, 1).astype(np.float64), 3)
    return np.where(np.isnan(x), None, x).tolist()

  succeeded = ~np.isnan(success_s)
  # never let go: the trial goes on to the end without a success, the hands pressing the box at the last step
  held = alive & ~succeeded & (force >= max(cfg.drop_force_lim, 1e-3))
  closest = np.where(np.isfinite(closest), closest, np.nan)
  stayed = succeeded & alive & (to_target < cfg.at_target)  # the box still there at the end, the robot up
  after_speed = np.where(after_steps > 0, after_sum / np.maximum(after_steps, 1), np.nan)
  after_speed = np.where(succeeded, after_speed, np.nan)
  outcomes = {
    "success_s": np.where(succeeded, success_s, None).tolist(),
    "fell": fell.tolist(),
    "dropped": dropped.tolist(),
    "held": held.tolist(),
    "closest_m": np.where(np.isnan(closest), None, np.round(closest, 4)).tolist(),
    "kept": np.where(succeeded, stayed, None).tolist(),
    "placed_m": np.where(succeeded, np.round(placed, 4), None).tolist(),
    "after_speed_mps": np.where(np.isnan(after_speed), None, np.round(after_speed, 4)).tolist(),
  }
  return {
    "name": case.name, "trials": n, "duration_s": duration_s, "box_size": cfg.size,
    "grip_friction": cfg.friction if task.grip_friction is None else float(np.mean(task.grip_friction)),
    "target_distance": case.target_distance, "waypoints": [list(p) for p in case.waypoints],
    "switch_radius": switch if case.waypoints else None,
    # Fig. 5's mapping of the distance the policy sees (--box.trained-distance, --box.keep-near, --box.keep-far)
    "seen_mapping": {"trained_distance": cfg.trained_distance, "keep_near": cfg.keep_near, "keep_far": cfg.keep_far},
    "success_rate": float(succeeded.mean()), "falls": float(fell.mean()), "box_drops": float(dropped.mean()),
    "held_at_end": float(held.mean()),
    "closest_median_m": float(np.nanmedian(closest)) if np.isfinite(closest).any() else None,
    "mean_success_s": float(np.nanmean(success_s)) if succeeded.any() else None,
    "placed_median_m": float(np.nanmedian(placed)) if succeeded.any() else None,
    "kept_on_target": float(stayed[succeeded].mean()) if succeeded.any() else None,
    "after_success_speed_mps": float(np.nanmedian(after_speed)) if np.isfinite(after_speed).any() else None,
    "trace_dt_s": every * env.policy_dt, "paths": kept(paths), "targets": kept(targets),
    "trace": {key: kept(v) for key, v in trace.items()}, "wall_s": time.perf_counter() - t0,
    **({"per_world": outcomes} if per_world else {}),
  }  # fmt: skip


def case_config(cfg, case: BoxCase):
  """The task config `cfg` (a box policy's) with the case's box, grip and targets in every world: a
  training's random sizes and frictions, its far targets (--box.long-share) and its moving ones
  (--box.move-share) are not evaluated (nor the gates --box.variety-from and
  --box.variety-at-target, which would gate nothing). A config without a box section comes back as
  it is, for the caller to refuse."""
  if not hasattr(cfg, "box"):
    return cfg
  grip = (0.0, 0.0) if case.grip_friction is None else (case.grip_friction, case.grip_friction)
  box = dataclasses.replace(
    cfg.box,
    size=case.box_size or cfg.box.size,
    size_range=(0.0, 0.0),
    grip_friction=grip,
    long_share=0.0,
    move_share=0.0,
  ).ungated()
  return dataclasses.replace(cfg, box=box)


def evaluate_box(checkpoint: str, case: BoxCase, trials: int, duration_s: float, device: str | None = None,
                 seed: int = 1, record: int = 8, recording: str | None = None, recording_worlds: int = 4,
                 per_world: bool = False, task_options: str = "") -> dict:  # fmt: skip
  """Rebuild the checkpoint's box task with `trials` worlds (the case's box size; then
  `task_options`, `catwarp train g1-box` options such as "--box.mass 2") and run the case;
  with `recording`, its first `recording_worlds` worlds are saved there for `catwarp view --replay`."""
  from catwarp.evaluate import env_and_policy_from_checkpoint

  env, policy = env_and_policy_from_checkpoint(
    checkpoint,
    trials,
    device,
    seed,
    episode_length_s=duration_s + 1.0,
    edit=lambda cfg: case_config(cfg, case),
    task_options=task_options,
  )
  if not isinstance(env.task, Targeted):
    raise ValueError(f"task {env.task.name} is no box transport: --target-distance and --waypoints are for g1-box")
  recorder = None
  if recording is not None:
    from catwarp.recording import recorder_for

    recorder = recorder_for(env, recording_worlds, {"checkpoint": str(checkpoint), "case": case.name})
  result = run_case(env, policy, case, duration_s, record, recorder, per_world)
  if recorder is not None:
    recorder.recording().save(recording)
  return result
