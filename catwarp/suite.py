"""The evaluation suite of a velocity-tracking policy: a command grid, push recovery and the paper's
protocol, all measured from MuJoCo-Warp's state in one rollout of one env.

Every case is a group of worlds with a fixed command (VelocityTask.set_commands); a world is one
trial from a fresh reset and ends at its first fall. Per case, from the base's state after a settle:

  v_xy_error      mean over trials of || mean_t v_xy - v_xy^des ||   (m/s, base frame)
  yaw_rate_error  mean over trials of | mean_t w_z - w_z^des |        (rad/s, base frame)
  v_error_mean    mean over trials of mean_t (v_x, v_y, w_z) - v^des, signed: where the error goes
                  (too slow, drifting to one side, turning), which v_xy_error's norm hides
  v_x_mae, v_y_mae, yaw_rate_mae   the same per step, | v_t - v^des | averaged over alive steps
  track_lin       the paper's linear tracking term exp(-||v^des_xy - v_xy|| / 0.25) per alive step
  falls           share of trials that fell
  asymmetry       mean over alive steps of || mu(s) - M_a mu(M_s s) ||_2, the symmetry loss of Eq. 5
                  on the suite's own states (tasks with a mirror; 0 for a mirror-symmetric policy): a
                  policy that turns or drifts one way where the terrain is symmetric shows it here
  episode_return  mean over trials of sum_t r_t (1 - delta_t) from the reset to the trial's end (a fall
                  or the end of the rollout): the env's reward down-scaled by CaT's termination
                  probability, the total of the paper's Fig. 3 (its ablation study)
The targets are on the trial means: a walking pelvis sways by about +-0.1 m/s within each stride,
which the per-step errors measure along with the tracking (they are reported beside). Push cases
walk at 0.6 m/s and get a horizontal velocity kick in a random direction at push_time_s; their
figure is the share of the trials alive at the kick that fall within push_window_s (also by the
kick's direction against the heading, falls_after_push_by_direction). The paper's
protocol (0.6 m/s, 250 trials of 20 s, deterministic policy) is one more case, measured from t = 0
with the violation rate of every constraint (share of alive steps with any element violated).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import torch
import warp as wp

from catwarp.config import require, require_finite

KICK_SECTORS = ("forward", "left", "backward", "right")
"""Where a kick points against the base's heading when it comes, each sector +-45 degrees."""


def _fell_share(after: np.ndarray, kicked: np.ndarray, mask: np.ndarray) -> float:
  """The share of the kicked trials of `mask` (bool, like after and kicked) that fell after the kick;
  NaN where none of them was kicked (all fell before it, or `mask` is empty): nothing was measured."""
  n = int(kicked[mask].sum())
  return float(after[mask].sum() / n) if n else math.nan


def kick_falls(row: dict) -> float:
  """The kick target's figure from a push case's row: the larger of its falls before the kick (of
  all its trials) and after it (of the trials kicked), so that a kick few trials lived to meet fails
  rather than passing on its survivors alone; NaN (the target not met) where no trial was kicked or
  the row is missing. A walking policy hardly falls before the kick, where this is
  falls_after_push."""
  after = row.get("falls_after_push", math.nan)
  return math.nan if after != after else max(float(row.get("falls_before_push", 0.0)), after)


def _by_sector(after: np.ndarray, kicked: np.ndarray, sector: np.ndarray, mask: np.ndarray) -> dict:
  """{KICK_SECTORS name: _fell_share of the trials of `mask` whose kick was in that sector}."""
  return {name: _fell_share(after, kicked, mask & (sector == i)) for i, name in enumerate(KICK_SECTORS)}


@dataclasses.dataclass(frozen=True)
class Case:
  name: str
  command: tuple[float, float, float]
  """(v_x, v_y, w_z) in the base frame, m/s and rad/s."""
  push: float = 0.0
  """Horizontal velocity kick (m/s) at push_time_s; 0 for none."""
  grid: bool = False
  """One of the command grid's cases (what the targets judge)."""


def _speed(x: float) -> str:
  return f"{x:.1f}" if round(x, 1) == x else f"{x:g}"


def grid(lo=(-0.5, -0.3, -0.5), hi=(1.0, 0.3, 0.5)) -> tuple[Case, ...]:
  """The command grid over a task's command range, lo and hi (v_x, v_y, w_z) each: forward at 0.3,
  0.6 and 1.0 of the largest v_x, backward at the most negative v_x, sideways and turning at each
  end of their ranges, walking at 0.6 of the largest v_x while turning at 0.6 of the largest w_z,
  and standing. The G1's range (the default) gives GRID. A direction the range does not reach (an
  end of the wrong sign) has no case."""
  (bx, ry, rw), (fx, ly, lw) = (tuple(round(float(x), 3) for x in v) for v in (lo, hi))
  out = []
  if fx > 0:
    out += [
      Case(f"forward {_speed(round(f * fx, 3))}", (round(f * fx, 3), 0.0, 0.0), grid=True) for f in (0.3, 0.6, 1.0)
    ]
  for ok, name, cmd in (
    (bx < 0, f"backward {_speed(-bx)}", (bx, 0.0, 0.0)),
    (ly > 0, f"left {_speed(ly)}", (0.0, ly, 0.0)),
    (ry < 0, f"right {_speed(-ry)}", (0.0, ry, 0.0)),
    (lw > 0, f"turn left {_speed(lw)}", (0.0, 0.0, lw)),
    (rw < 0, f"turn right {_speed(-rw)}", (0.0, 0.0, rw)),
    (fx > 0 and lw > 0, "walk and turn", (round(0.6 * fx, 3), 0.0, round(0.6 * lw, 3))),
  ):
    if ok:
      out.append(Case(name, cmd, grid=True))
  return (*out, Case("stand", (0.0, 0.0, 0.0), grid=True))


GRID = grid()
"""The G1's grid: forward 0.3 / 0.6 / 1.0, backward 0.5, left and right 0.3, turns of 0.5 rad/s
each way, walking at 0.6 while turning at 0.3, standing."""


def _grid(lo, hi) -> tuple[Case, ...]:
  """grid(lo, hi), or GRID without a range."""
  return GRID if lo is None else grid(lo, hi)


PUSHES = (
  Case("push 0.3", (0.6, 0.0, 0.0), 0.3),
  Case("push 0.6", (0.6, 0.0, 0.0), 0.6),
  Case("push 1.0", (0.6, 0.0, 0.0), 1.0),
)
PROTOCOL = Case("paper protocol", (0.6, 0.0, 0.0))


@dataclasses.dataclass
class SuiteConfig:
  """Sizes, times and targets of the evaluation suite."""

  trials: int = 64
  """Trials (worlds) per grid and push case."""
  protocol_trials: int = 250
  """Trials of the paper's protocol case."""
  duration_s: float = 20.0
  """Length of every trial, s (the protocol's 20 s)."""
  settle_s: float = 2.0
  """Grid errors are measured after this long."""
  push_time_s: float = 5.0
  """When the push cases get their kick, s."""
  push_window_s: float = 5.0
  """A pushed trial that falls within this long after the kick counts as a fall."""
  seed: int = 1
  """Seed of the resets and of the push directions."""
  max_v_xy_error: float = 0.05
  """Target on every grid case's v_xy_error, m/s."""
  max_yaw_rate_error: float = 0.1
  """Target on every grid case's yaw_rate_error, rad/s."""
  max_push_falls: float = 0.02
  """Target on the share of falls after the 0.6 m/s kick."""
  tile_trials: int = 8
  """Rough terrain: trials per (level, kind) tile of the terrain grid, at 0.6 m/s."""
  max_terrain_falls: float = 0.05
  """Rough terrain: target on the share of falls at medium difficulty, in the protocol and after
  the 0.6 m/s kick there."""
  grid_lo: tuple[float, float, float] | None = None
  """The command grid's lower ends (v_x, v_y, w_z) instead of the task's training range (with
  grid_hi): a policy trained on a wider range judged by the G1's grid, `--suite-config.grid-lo -0.5
  -0.3 -0.5 --suite-config.grid-hi 1.0 0.3 0.5`. None: the grid spans the task's own range."""
  grid_hi: tuple[float, float, float] | None = None
  """The command grid's upper ends, with grid_lo."""

  def grid_range(self, task_lo, task_hi) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(lo, hi) of the command grid: grid_lo and grid_hi where given, else the task's range."""
    if self.grid_lo is None:
      return tuple(task_lo), tuple(task_hi)
    return tuple(self.grid_lo), tuple(self.grid_hi)

  def validate(self, policy_dt: float | None = None) -> None:
    """Ranges and finiteness; with policy_dt (once the env is built) also a trial of >= one step."""
    sec = "suite_config"
    require_finite(self, sec)
    for name in ("trials", "protocol_trials", "tile_trials"):
      require(getattr(self, name) >= 1, sec, name, "must be >= 1", getattr(self, name))
    require(self.duration_s > 0, sec, "duration_s", "must be > 0", self.duration_s)
    require(0 <= self.seed <= 2**31 - 1, sec, "seed", "must lie in [0, 2147483647]", self.seed)
    if policy_dt is not None:
      require(
        self.duration_s >= policy_dt,
        sec,
        "duration_s",
        f"must be at least one policy step ({policy_dt} s)",
        self.duration_s,
      )
    require(0 <= self.settle_s < self.duration_s, sec, "settle_s", "must lie in [0, duration_s)", self.settle_s)
    require(0 < self.push_time_s < self.duration_s, sec, "push_time_s", "must lie in (0, duration_s)", self.push_time_s)
    require(self.push_window_s > 0, sec, "push_window_s", "must be > 0", self.push_window_s)
    for name in ("max_v_xy_error", "max_yaw_rate_error", "max_push_falls", "max_terrain_falls"):
      require(getattr(self, name) >= 0, sec, name, "must be >= 0", getattr(self, name))
    both = (self.grid_lo, self.grid_hi)
    require((both[0] is None) == (both[1] is None), sec, "grid_lo", "needs --suite-config.grid-hi too", both)
    if both[0] is not None:
      lo, hi = (np.asarray(v, float) for v in both)
      ok = lo.shape == hi.shape == (3,) and bool(np.all(lo <= hi))
      require(ok, sec, "grid_lo", "must be 3 values <= --suite-config.grid-hi elementwise", both)


def cases(lo=None, hi=None) -> tuple[Case, ...]:
  """The flat suite's cases: the grid over the command range lo, hi (GRID without one), the pushes
  and the protocol."""
  return _grid(lo, hi) + PUSHES + (PROTOCOL,)


def base_velocity(qpos: torch.Tensor, qvel: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
  """(v (N, 3) linear velocity in the base frame, w_z (N,) yaw rate) of a free base: qpos (N, >= 7)
  with the quaternion (w, x, y, z) at 3:7, qvel (N, >= 6) with the world linear velocity at 0:3 and
  the body-frame angular velocity at 3:6 (MuJoCo's free joint)."""
  w, u = qpos[:, 3:4], qpos[:, 4:7]
  v = qvel[:, 0:3]
  # R^T v for a unit quaternion: v - 2w (u x v) + 2 u x (u x v)
  uv = torch.linalg.cross(u, v)
  return v - 2 * w * uv + 2 * torch.linalg.cross(u, uv), qvel[:, 5]


def element_names(task) -> dict[str, tuple[str, ...]]:
  """The names of the elements of each constraint term of `task` that has several: its joints (in
  action order) for a term of one element per joint, its feet for one of one element per foot,
  else the element's index."""
  joints = tuple(getattr(task, "joints", ()))
  description = getattr(task, "description", None)
  feet = tuple(description.feet) if description is not None else ()
  out = {}
  for term in task.layout.terms:
    if term.size > 1:
      known = joints if term.size == len(joints) else feet if term.size == len(feet) else ()
      out[term.name] = known or tuple(str(i) for i in range(term.size))
  return out


class Meter:
  """Per-world sums over a suite rollout, on the device; `summary()` groups them by case.

  commands (N, 3), case_of (N,) index into `case_list`, push_step: the step (0-based) after which
  the kicks are applied, settle_steps: grid figures count steps from this one on. element_names:
  the names of the elements of the terms that have several (a joint's, a foot's: element_names()),
  whose violation rates summary() then gives one by one (violation_by_element)."""

  def __init__(self, case_list, commands: torch.Tensor, case_of: torch.Tensor, settle_steps: int, push_step: int,
               window_steps: int, term_slices: dict[str, slice] | None = None, hard: torch.Tensor | None = None,
               bounded: torch.Tensor | None = None,
               element_names: dict[str, tuple[str, ...]] | None = None):  # fmt: skip
    n, dev = commands.shape[0], commands.device
    self.case_list, self.commands, self.case_of = case_list, commands, case_of
    self.settle_steps, self.push_step, self.window_steps = settle_steps, push_step, window_steps
    self.term_slices, self.hard = term_slices or {}, hard
    z = lambda *s: torch.zeros((n, *s), dtype=torch.float64, device=dev)  # noqa: E731
    self.alive = torch.ones(n, dtype=torch.bool, device=dev)
    self.fell_at = torch.full((n,), -1, dtype=torch.long, device=dev)
    self.left_at = torch.full((n,), -1, dtype=torch.long, device=dev)
    self.bounded = bounded  # (N,) bool: the worlds that record's `inside` holds (None: every world, once given)
    self.steps_all, self.state_steps_all, self.track_all = z(), z(), z()
    self.steps, self.v_sum, self.abs_err, self.track = z(), z(3), z(3), z()
    self.ret, self.asym = z(), z()
    self.has_asym = False
    self.violated = z(len(self.term_slices) + 2)  # per term, then any hard, any soft
    self.element_names = element_names or {}
    self.kick_sector: torch.Tensor | None = None  # (N,) long, KICK_SECTORS index of each world's kick
    width = max((sl.stop for sl in self.term_slices.values()), default=0)
    self.violated_element = z(width) if self.element_names else None  # per constraint element
    self.t = 0

  def set_kicks(self, qpos: torch.Tensor, kick_xy: torch.Tensor) -> None:
    """At the kick: where each world's kick (N, 2), world frame, points against its base's heading
    then (qpos (N, 7+)), one of KICK_SECTORS (each +-45 degrees about its direction)."""
    w, x, y, z = (qpos[:, 3 + i].double() for i in range(4))
    yaw = torch.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    rel = torch.atan2(kick_xy[:, 1].double(), kick_xy[:, 0].double()) - yaw
    self.kick_sector = torch.round(rel / (math.pi / 2)).long() % len(KICK_SECTORS)

  def record(self, qpos, qvel, c: torch.Tensor | None, done: torch.Tensor, timeout: torch.Tensor,
             reward: torch.Tensor | None = None, delta: torch.Tensor | None = None,
             inside: torch.Tensor | None = None, asym: torch.Tensor | None = None) -> None:  # fmt: skip
    """One policy step: the state after it, the constraints c (N, ncstr), the env's done and
    time-out flags (N,) and its reward and CaT delta (N,). Worlds that ended earlier are not
    counted; a world that ends at this step counts with its constraints and reward (computed before
    its reset) but not with its state, which is already the reset's. `inside` (N,) bool: whether
    each world's state is still where its case is judged (its terrain tile); a world that leaves
    ends there as a world that ends does, but without a fall (left_at). `asym` (N,): each world's
    || mu(s) - M_a mu(M_s s) || at the state this step's action came from."""
    a = self.alive
    if inside is not None:
      if self.bounded is None:
        self.bounded = torch.ones_like(a)
      left = a & ~done.bool() & ~inside.bool()
      self.left_at = torch.where(left, torch.full_like(self.left_at, self.t), self.left_at)
      done = done.bool() | left  # the state off its tile is not counted, and the trial stops there
      timeout = timeout.bool() | left
    if asym is not None:
      self.has_asym = True
      self.asym += asym.double() * a.double()
    if reward is not None:
      scaled = reward.double() * (1.0 - delta.double()) if delta is not None else reward.double()
      self.ret += scaled * a.double()
    v, wz = base_velocity(qpos, qvel)
    meas = torch.stack([v[:, 0], v[:, 1], wz], 1).double()
    err = meas - self.commands
    track = torch.exp(-err[:, :2].norm(dim=1) / 0.25)
    self.steps_all += a.double()
    af = (a & ~done.bool()).double()  # alive through this step: its state is its own
    self.state_steps_all += af
    self.track_all += track * af
    if self.t >= self.settle_steps:
      self.steps += af
      self.v_sum += meas * af[:, None]
      self.abs_err += err.abs() * af[:, None]
      self.track += track * af
    if c is not None and self.term_slices:
      viol = c > 0
      cols = [viol[:, sl].any(-1) for sl in self.term_slices.values()]
      cols += [(viol & self.hard).any(-1), (viol & ~self.hard).any(-1)]
      self.violated += torch.stack(cols, 1).double() * a.double()[:, None]
      if self.violated_element is not None:
        self.violated_element += viol.double() * a.double()[:, None]
    fell = done.bool() & ~timeout.bool() & a
    self.fell_at = torch.where(fell, torch.full_like(self.fell_at, self.t), self.fell_at)
    self.alive = a & ~done.bool()
    self.t += 1

  def summary(self, groups: np.ndarray | None = None) -> list[dict]:
    """One dict per case (host floats). `groups` (N,) labels the worlds (a rough kick's tile kinds):
    a push case then also gives falls_after_push_by, its falls after the kick per label."""
    h = {
      k: getattr(self, k).cpu().numpy()
      for k in (
        "steps_all",
        "asym",
        "state_steps_all",
        "track_all",
        "steps",
        "ret",
        "v_sum",
        "abs_err",
        "track",
        "violated",
        "fell_at",
        "left_at",
      )
    }
    per_element = self.violated_element.cpu().numpy() if self.violated_element is not None else None
    case_of, cmd = self.case_of.cpu().numpy(), self.commands.cpu().numpy()
    bounded = self.bounded.cpu().numpy() if self.bounded is not None else np.zeros(len(case_of), bool)
    out = []
    for i, case in enumerate(self.case_list):
      w = case_of == i
      fell_at = h["fell_at"][w]
      row: dict = {
        "name": case.name,
        "command": list(case.command),
        "trials": int(w.sum()),
        "grid": case.grid,
        "falls": float(np.mean(fell_at >= 0)),
      }
      if bounded[w].any():  # the share of trials that walked off where they are judged, and when
        left_at = h["left_at"][w]
        row.update(walked_off=float(np.mean(left_at >= 0)),
                   walked_off_step=float(np.mean(left_at[left_at >= 0])) if (left_at >= 0).any() else math.nan)  # fmt: skip
      steps, measured = h["steps"][w], h["steps"][w] > 0
      mean_v = h["v_sum"][w][measured] / steps[measured][:, None]
      e = mean_v - cmd[w][measured]
      nsteps = max(float(steps.sum()), 1.0)
      row.update(
        v_xy_error=float(np.linalg.norm(e[:, :2], axis=1).mean()) if measured.any() else math.nan,
        yaw_rate_error=float(np.abs(e[:, 2]).mean()) if measured.any() else math.nan,
        v_error_mean=[float(x) for x in e.mean(0)] if measured.any() else [math.nan] * 3,
        v_x_mae=float(h["abs_err"][w][:, 0].sum() / nsteps),
        v_y_mae=float(h["abs_err"][w][:, 1].sum() / nsteps),
        yaw_rate_mae=float(h["abs_err"][w][:, 2].sum() / nsteps),
        track_lin=float(h["track"][w].sum() / nsteps),
        episode_return=float(h["ret"][w].mean()) if w.any() else math.nan,
        measured_trials=int(measured.sum()),
      )
      if self.has_asym:
        row["asymmetry"] = float(h["asym"][w].sum() / max(float(h["steps_all"][w].sum()), 1.0))
      if case.push:
        # the kick comes before step push_step: a trial that fell at an earlier step was not kicked
        kicked = (fell_at < 0) | (fell_at >= self.push_step)
        after = (fell_at >= self.push_step) & (fell_at < self.push_step + self.window_steps)
        row.update(push=case.push, falls_before_push=float(np.mean(~kicked)),
                   falls_after_push=_fell_share(after, kicked, np.ones(len(kicked), bool)))  # fmt: skip
        if groups is not None:
          g = groups[w]
          row["falls_after_push_by"] = {str(k): _fell_share(after, kicked, g == k) for k in dict.fromkeys(g.tolist())}
        if self.kick_sector is not None:  # which way the kicks that felled them pointed
          sector = self.kick_sector.cpu().numpy()[w]
          row["falls_after_push_by_direction"] = _by_sector(after, kicked, sector, np.ones(len(sector), bool))
          row["kicks_by_direction"] = {name: int(kicked[sector == i].sum()) for i, name in enumerate(KICK_SECTORS)}
          if groups is not None:
            row["falls_after_push_by_kind_direction"] = {
              str(k): _by_sector(after, kicked, sector, g == k) for k in dict.fromkeys(g.tolist())
            }
      # every case: the share of alive steps with a constraint violated (where turning, say, strains them)
      viol = h["violated"][w].sum(0) / max(float(h["steps_all"][w].sum()), 1.0)
      row.update(
        violation_rate={k: float(v) for k, v in zip(self.term_slices, viol)},
        hard_violation_rate=float(viol[-2]) if self.term_slices else math.nan,
        soft_violation_rate=float(viol[-1]) if self.term_slices else math.nan,
      )
      if per_element is not None:  # which joint or foot: only the elements violated at all
        rates = per_element[w].sum(0) / max(float(h["steps_all"][w].sum()), 1.0)
        row["violation_by_element"] = {
          term: {name: float(r) for name, r in zip(names, rates[self.term_slices[term]]) if r > 0}
          for term, names in self.element_names.items()
        }
      if case is PROTOCOL:  # the paper's figure: the tracking term over the whole trial
        row.update(track_lin=float(h["track_all"][w].sum() / max(float(h["state_steps_all"][w].sum()), 1.0)))
      out.append(row)
    return out


def judge(rows: list[dict], cfg: SuiteConfig) -> dict:
  """The walk targets: every grid case within both error bounds and without falls, and at most
  max_push_falls after the 0.6 m/s kick, and before it (kick_falls; a target with no case measured is
  not met). Returns
  {target: bool} and 'walks' (all of them)."""
  names = {c.name for c in GRID}  # rows written before they said whether they were grid cases
  on_grid = [r for r in rows if r.get("grid", r["name"] in names)]
  push = [r for r in rows if r.get("push") == 0.6]
  ok = lambda x, lim: x == x and x <= lim  # noqa: E731  (NaN: no trial measured)
  passed = {
    "v_xy_error": all(ok(r["v_xy_error"], cfg.max_v_xy_error) for r in on_grid) and bool(on_grid),
    "yaw_rate_error": all(ok(r["yaw_rate_error"], cfg.max_yaw_rate_error) for r in on_grid) and bool(on_grid),
    "no_falls": all(r["falls"] == 0 for r in on_grid) and bool(on_grid),
    "push_0.6": all(ok(kick_falls(r), cfg.max_push_falls) for r in push) and bool(push),
  }
  return {**passed, "walks": all(passed.values())}


@torch.no_grad()
def _rollout(
  env,
  policy,
  cfg: SuiteConfig,
  case_list: tuple[Case, ...],
  sizes: list[int],
  bounds: np.ndarray | None = None,
  groups: np.ndarray | None = None,
) -> list[dict]:
  """Every world one trial of its case (sizes[i] worlds for case_list[i], in order): fixed
  commands, the kicks at push_time_s, the Meter's rows. `bounds` (N, 4): each world's (x_lo, x_hi,
  y_lo, y_hi) in m (inf where unbounded); a trial whose base leaves them stops there (Meter.record's
  `inside`). `groups` (N,): labels for the push cases' falls per label (Meter.summary)."""
  cfg.validate(env.policy_dt)
  if env.nworld != sum(sizes):
    raise ValueError(f"the suite needs {sum(sizes)} worlds, the env has {env.nworld}")
  dev = env.torch_device
  case_of = torch.repeat_interleave(torch.arange(len(case_list), device=dev), torch.tensor(sizes, device=dev))
  commands = torch.tensor([c.command for c in case_list], dtype=torch.float64, device=dev)[case_of]
  kick = torch.tensor([c.push for c in case_list], dtype=torch.float64, device=dev)[case_of]
  gen = torch.Generator(device="cpu").manual_seed(cfg.seed)
  angle = (2 * math.pi * torch.rand(env.nworld, generator=gen, dtype=torch.float64)).to(dev)
  kick_xy = torch.stack([kick * torch.cos(angle), kick * torch.sin(angle)], 1).float()

  env.task.set_commands(env.io, commands.cpu().numpy())
  env.set_progress(1.0)
  env.reset()
  steps = int(round(cfg.duration_s / env.policy_dt))
  push_step = int(round(cfg.push_time_s / env.policy_dt))
  layout = env.task.layout
  hard = torch.tensor([t.hard for t in layout.terms for _ in range(t.size)], device=dev)
  box = torch.as_tensor(bounds, dtype=torch.float32, device=dev) if bounds is not None else None
  meter = Meter(case_list, commands, case_of, int(round(cfg.settle_s / env.policy_dt)), push_step,
                int(round(cfg.push_window_s / env.policy_dt)), layout.slices(), hard,
                torch.isfinite(box).any(1) if box is not None else None, element_names(env.task))  # fmt: skip
  mirror = _mirror_of(env)
  qpos, qvel = wp.to_torch(env.d.qpos), wp.to_torch(env.d.qvel)
  obs, c, done, timeout = env.view("obs"), env.view("c"), env.view("done"), env.view("timeout")
  reward, delta = env.view("reward"), env.view("delta")
  for t in range(steps):
    if t == push_step:  # the kick, written into MuJoCo-Warp's state between two policy steps
      qvel[:, 0:2] += kick_xy * meter.alive[:, None]
      meter.set_kicks(qpos, kick_xy)
    mu = policy.mu(obs)
    asym = (mu - mirror.act(policy.mu(mirror.obs(obs)))).norm(dim=-1) if mirror is not None else None
    env.step(mu)
    inside = None
    if box is not None:
      x, y = qpos[:, 0], qpos[:, 1]
      inside = (x >= box[:, 0]) & (x <= box[:, 1]) & (y >= box[:, 2]) & (y <= box[:, 3])
    meter.record(qpos, qvel, c, done, timeout, reward, delta, inside, asym)
  env.task.set_commands(env.io, None)
  return meter.summary(groups)


def _mirror_of(env):
  """The env's task's observation and action mirror (a TorchMirror on its device) for the suite's
  `asymmetry`, or None where the task or its robot has none."""
  from catwarp.symmetry import task_mirror

  try:
    return task_mirror(env.task, env.mjm, env.torch_device)
  except ValueError:
    return None


def _result(rows: list[dict], passed: dict, cfg: SuiteConfig, t0: float, **extra) -> dict:
  return {
    "cases": rows,
    "targets": {
      "max_v_xy_error": cfg.max_v_xy_error,
      "max_yaw_rate_error": cfg.max_yaw_rate_error,
      "max_push_falls": cfg.max_push_falls,
      "max_terrain_falls": cfg.max_terrain_falls,
    },
    "passed": passed,
    "config": dataclasses.asdict(cfg),
    **extra,
    "wall_s": time.perf_counter() - t0,
  }


def run_suite(env, policy, cfg: SuiteConfig) -> dict:
  """The suite on `env` (a VelocityTask env of exactly suite_worlds(cfg) worlds, unstaggered clocks,
  episodes longer than duration_s) with the deterministic `policy`. Returns the JSON-ready result."""
  t0 = time.perf_counter()
  case_list = cases(*cfg.grid_range(*env.task.command_range()))  # the task's own range, unless cfg names one
  sizes = [cfg.protocol_trials if c is PROTOCOL else cfg.trials for c in case_list]
  rows = _rollout(env, policy, cfg, case_list, sizes)
  return _result(rows, judge(rows, cfg), cfg, t0)


PAPER_KINDS = ("flat", "perlin", "checker", "blocks")
"""The paper's four terrain kinds (Sec. V-A): its protocol spreads its trials over them."""
ROUGH_PUSH = Case("push 0.6 rough", (0.6, 0.0, 0.0), 0.6)


def terrain_layout(cfg: SuiteConfig, kinds: tuple[str, ...], nrow: int):
  """The rough-terrain suite's cases and where their worlds walk: (case_list, sizes, levels (N,),
  kinds (N,) as column indices). One case per (level, kind) tile with tile_trials trials; the 0.6
  m/s kick on every kind at medium difficulty (nrow // 2) with `trials`; the paper's protocol
  spread over its four kinds (those present) at medium difficulty."""
  medium = nrow // 2
  case_list, sizes, levels, cols = [], [], [], []

  def add(case, n, lv, kd):
    case_list.append(case)
    sizes.append(n)
    levels.extend(lv)
    cols.extend(kd)

  for level in range(nrow):
    for k, kind in enumerate(kinds):
      add(Case(f"{kind} L{level}", (0.6, 0.0, 0.0)), cfg.tile_trials, [level] * cfg.tile_trials, [k] * cfg.tile_trials)
  spread = lambda n, choice: [choice[i % len(choice)] for i in range(n)]  # noqa: E731
  add(ROUGH_PUSH, cfg.trials, [medium] * cfg.trials, spread(cfg.trials, list(range(len(kinds)))))
  paper = [kinds.index(k) for k in PAPER_KINDS if k in kinds] or list(range(len(kinds)))
  add(PROTOCOL, cfg.protocol_trials, [medium] * cfg.protocol_trials, spread(cfg.protocol_trials, paper))
  return tuple(case_list), sizes, np.array(levels, np.int32), np.array(cols, np.int32)


def terrain_suite_worlds(cfg: SuiteConfig, nkinds: int, nrow: int) -> int:
  """Worlds of the terrain suite; refuses a command grid (cfg.grid_lo), which it has none of."""
  if cfg.grid_lo is not None:
    raise ValueError("--suite-config.grid-lo: the terrain suite has no command grid (its tiles are walked at 0.6 m/s)")
  return cfg.tile_trials * nkinds * nrow + cfg.trials + cfg.protocol_trials


def falls_up_to(by_kind: dict, level: int, limit: float) -> dict:
  """The falls of every kind on the levels 0..level of a terrain table (by_kind[kind]["falls"] per
  level): the worst share and its tile, and the kinds above `limit` on any of those levels (the
  issue-29 target: <= 5 % on every kind up to the medium level). NaN (no trial) counts as over."""
  worst, at, over = -1.0, None, []
  for kind, v in by_kind.items():
    falls = v["falls"][: level + 1]
    if any(not (f <= limit) for f in falls):  # NaN too
      over.append(kind)
    for lv, f in enumerate(falls):
      if f == f and f > worst:
        worst, at = float(f), f"{kind} L{lv}"
  return {"level": level, "limit": limit, "worst": worst if at else math.nan, "worst_at": at, "over_limit": over}


def tile_bounds(grid, levels: np.ndarray, cols: np.ndarray, ntile_worlds: int) -> np.ndarray:
  """(N, 4) float32 (x_lo, x_hi, y_lo, y_hi), m: the first ntile_worlds worlds (the tile cases) held
  to their own tile (levels[w], cols[w]) of `grid`, the others unbounded (inf)."""
  n = len(levels)
  out = np.tile(np.array([-np.inf, np.inf, -np.inf, np.inf], np.float32), (n, 1))
  centre = grid.tile_centres()[levels[:ntile_worlds] * grid.ncol + cols[:ntile_worlds]]
  half = 0.5 * grid.cfg.tile_size
  out[:ntile_worlds] = np.stack([centre[:, 0] - half, centre[:, 0] + half, centre[:, 1] - half, centre[:, 1] + half], 1)
  return out


def kind_bounds(grid, cols: np.ndarray, allowed: set[int]) -> np.ndarray:
  """(N, 2) float32 (x_lo, x_hi), m: the run of neighbouring `allowed` columns around each world's
  column cols[w] (kinds lie along x), open (inf) where the run reaches the grid's edge (the flat
  border lies beyond it). Worlds whose own column is not allowed are unbounded."""
  out = np.tile(np.array([-np.inf, np.inf], np.float32), (len(cols), 1))
  x0, size = float(grid.origin[0]), grid.cfg.tile_size
  for w, c in enumerate(cols):
    if c not in allowed:
      continue
    lo, hi = c, c
    while lo - 1 >= 0 and lo - 1 in allowed:
      lo -= 1
    while hi + 1 < grid.ncol and hi + 1 in allowed:
      hi += 1
    out[w] = (x0 + size * lo if lo > 0 else -np.inf, x0 + size * (hi + 1) if hi + 1 < grid.ncol else np.inf)
  return out


def terrain_passed(table: dict, medium: int, protocol_falls: float, push_falls: float, cfg: SuiteConfig) -> dict:
  """The terrain suite's verdict from its table (by_kind: each kind's falls, v_xy_error and
  yaw_rate_error per level), the protocol's falls and the kick's (kick_falls of its case): each
  target's bool and `walks`, all of them."""
  kinds, lim = list(table), cfg.max_terrain_falls
  ok = lambda x, bound: x == x and x <= bound  # noqa: E731  (NaN: no trial measured)
  passed = {
    "medium_v_xy_error": all(ok(table[k]["v_xy_error"][medium], cfg.max_v_xy_error) for k in kinds),
    "medium_yaw_rate_error": all(ok(table[k]["yaw_rate_error"][medium], cfg.max_yaw_rate_error) for k in kinds),
    "medium_falls": float(np.mean([table[k]["falls"][medium] for k in kinds])) <= lim,
    "protocol_falls": protocol_falls <= lim,
    "push_0.6_rough": ok(push_falls, lim),
  }
  passed["walks"] = all(passed.values())
  return passed


def run_terrain_suite(env, policy, cfg: SuiteConfig) -> dict:
  """The suite on rough terrain (a RoughVelocityTask env of terrain_suite_worlds worlds): every
  tile's falls and tracking at 0.6 m/s, a table per kind and level, the kick at medium difficulty
  and the paper's protocol there. A tile's trial is judged on that tile alone: it stops where the
  robot walks off it (4-5.7 m from the centre of an 8 m tile, from 6.7 s on at 0.6 m/s), and only
  a fall before that counts; `walked_off` is the share that walked off. Without the stop a 20 s
  trial spent most of its time on the neighbouring tiles of other kinds and levels. The kick and
  the protocol walk their 20 s, the protocol on the paper's kinds alone: a trial that walks onto a
  kind the paper did not use (a stair tile beside the blocks, say) stops there without a fall, as
  the paper's grid had no other kinds for it to reach. `terrain.paper_kinds` (where the grid has other
  kinds too) is the same verdict on the paper's kinds alone (Sec. V-A: flat, perlin, checker,
  blocks), the kick still over every kind. Targets: at most max_terrain_falls falls at
  medium difficulty (the mean over the kinds), in the protocol and around the kick (kick_falls:
  before it and after it), and every
  kind tracked there: its v_xy error within max_v_xy_error and its yaw-rate error (a walk that
  turns away from the commanded 0 rad/s) within max_yaw_rate_error."""
  t0 = time.perf_counter()
  task = env.task
  grid = task.grid
  kinds = grid.cfg.kinds
  case_list, sizes, levels, cols = terrain_layout(cfg, kinds, grid.nrow)
  bounds = tile_bounds(grid, levels, cols, cfg.tile_trials * len(kinds) * grid.nrow)
  protocol = slice(len(levels) - cfg.protocol_trials, len(levels))  # terrain_layout puts it last
  paper = {kinds.index(k) for k in PAPER_KINDS if k in kinds}
  bounds[protocol, :2] = kind_bounds(grid, cols[protocol], paper if len(paper) < len(kinds) else set())
  task.set_tiles(env.io, levels, cols)
  try:
    rows = _rollout(env, policy, cfg, case_list, sizes, bounds, groups=np.array(kinds)[cols])
  finally:
    task.set_tiles(env.io, None)
  medium = grid.nrow // 2
  by_name = {r["name"]: r for r in rows}
  table = {
    kind: {
      "falls": [by_name[f"{kind} L{lv}"]["falls"] for lv in range(grid.nrow)],
      "v_xy_error": [by_name[f"{kind} L{lv}"]["v_xy_error"] for lv in range(grid.nrow)],
      "v_x_bias": [by_name[f"{kind} L{lv}"]["v_error_mean"][0] for lv in range(grid.nrow)],
      "yaw_rate_error": [by_name[f"{kind} L{lv}"]["yaw_rate_error"] for lv in range(grid.nrow)],
      "walked_off": [by_name[f"{kind} L{lv}"]["walked_off"] for lv in range(grid.nrow)],
    }
    for kind in kinds
  }
  medium_falls = float(np.mean([table[k]["falls"][medium] for k in kinds]))
  protocol, push = by_name[PROTOCOL.name]["falls"], kick_falls(by_name[ROUGH_PUSH.name])
  passed = terrain_passed(table, medium, protocol, push, cfg)
  terrain = {
    "levels": grid.nrow,
    "medium_level": medium,
    "medium_falls": medium_falls,
    "by_kind": table,
    "up_to_medium": falls_up_to(table, medium, cfg.max_terrain_falls),
  }
  paper = [k for k in kinds if k in PAPER_KINDS]
  if paper and len(paper) < len(kinds):  # the verdict on the paper's terrain alone, beside the whole one
    sub = {k: table[k] for k in paper}
    terrain["paper_kinds"] = {
      "kinds": paper,
      "passed": terrain_passed(sub, medium, protocol, push, cfg),
      "up_to_medium": falls_up_to(sub, medium, cfg.max_terrain_falls),
    }
  return _result(rows, passed, cfg, t0, terrain=terrain)


def suite_worlds(cfg: SuiteConfig, lo=None, hi=None) -> int:
  """Worlds of the flat suite over the command range lo, hi (GRID's without one)."""
  return cfg.trials * (len(_grid(lo, hi)) + len(PUSHES)) + cfg.protocol_trials


def evaluate_suite(
  checkpoint: str,
  cfg: SuiteConfig | None = None,
  device: str | None = None,
  task: str | None = None,
  task_options: str = "",
  symmetrize: bool = False,
) -> dict:
  """Rebuild the checkpoint's env with one world per trial and run its task's suite (HasSuite: the
  velocity one, or the rough-terrain one for a task on tiles); with `task`, that task's env and
  suite instead, with the checkpoint's actor; with `task_options`, a variant of the task; with
  `symmetrize`, the actor mirror-symmetrised (env_and_policy_from_checkpoint)."""
  from catwarp.capabilities import HasSuite
  from catwarp.checkpoints import load_checkpoint
  from catwarp.evaluate import env_and_policy_from_checkpoint

  cfg = cfg or SuiteConfig()
  cfg.validate()  # before the env is built; the rollout adds the policy-step check

  def worlds(task) -> int:
    if not isinstance(task, HasSuite):
      raise ValueError(f"task {task.name} has no evaluation suite (--suite): use catwarp eval without it")
    return task.suite_worlds(cfg)

  env, policy = env_and_policy_from_checkpoint(
    checkpoint, worlds, device, cfg.seed, episode_length_s=cfg.duration_s + 1.0, resample_s=cfg.duration_s + 1.0,
    task=task, task_options=task_options, symmetrize=symmetrize,
  )  # fmt: skip
  trained_on = {"trained_on": load_checkpoint(checkpoint)["task"]} if task is not None else {}
  variant = {"task_options": task_options} if task_options.strip() else {}
  return {
    "checkpoint": str(checkpoint),
    "task": env.task.name,
    **trained_on,
    **variant,
    **({"symmetrize": True} if symmetrize else {}),
    **env.task.run_suite(env, policy, cfg),
  }


def format_table(result: dict) -> str:
  """The suite as a plain-text table (one line per case)."""
  head = (f"{'case':<16} {'command':>17} {'falls':>6} {'v_xy err':>9} {'yaw err':>8} {'vx mae':>7} {'vy mae':>7} "
          f"{'yaw mae':>8} {'track':>6} {'hard %':>7} {'soft %':>7}")  # fmt: skip
  lines = [head]
  for r in result["cases"]:
    cmd = "(" + ", ".join(f"{x:+.1f}" for x in r["command"]) + ")"
    falls = r.get("falls_after_push", r["falls"])
    lines.append(
      f"{r['name']:<16} {cmd:>17} {100 * falls:5.1f}% {r['v_xy_error']:9.3f} {r['yaw_rate_error']:8.3f} "
      f"{r['v_x_mae']:7.3f} {r['v_y_mae']:7.3f} {r['yaw_rate_mae']:8.3f} {r['track_lin']:6.3f} "
      f"{100 * r['hard_violation_rate']:7.3f} {100 * r['soft_violation_rate']:7.3f}"
    )
  lines.append(
    "falls: of the trials (push cases: within the window after the kick); hard/soft %: alive steps with a constraint violated"
  )
  if "terrain" in result:  # falls per kind and level, the medium level marked
    t = result["terrain"]
    levels = range(t["levels"])
    lines.append(
      "falls % by terrain level (" + f"medium = L{t['medium_level']}" + "): " + " ".join(f"L{i:<4}" for i in levels)
    )
    for kind, v in t["by_kind"].items():
      lines.append(f"  {kind:<12} " + " ".join(f"{100 * f:5.1f}" for f in v["falls"]))
    if all("v_x_bias" in v for v in t["by_kind"].values()):  # results written before it lack it
      lines.append("v_x - v_x^des by terrain level (m/s; < 0: too slow): " + " ".join(f"L{i:<5}" for i in levels))
      for kind, v in t["by_kind"].items():
        lines.append(f"  {kind:<12} " + " ".join(f"{b:+6.3f}" for b in v["v_x_bias"]))
    if all("yaw_rate_error" in v for v in t["by_kind"].values()):  # results written before it lack it
      lines.append("yaw-rate error by terrain level (rad/s): " + " ".join(f"L{i:<5}" for i in levels))
      for kind, v in t["by_kind"].items():
        lines.append(f"  {kind:<12} " + " ".join(f"{b:6.3f}" for b in v["yaw_rate_error"]))
    left = [x for v in t["by_kind"].values() for x in v.get("walked_off", [])]
    if left:  # results written before the tile stop lack it
      lines.append(
        f"  each tile's trials stop where they walk off it ({100 * float(np.mean(left)):.0f} % of them did); "
        "a fall counts before that"
      )
    protocol = next((r for r in result["cases"] if r["name"] == PROTOCOL.name), {})
    if "walked_off" in protocol:
      lines.append(
        f"  the protocol's trials stop where they walk onto a kind the paper did not use "
        f"({100 * protocol['walked_off']:.0f} % of them did)"
      )
    kick = next((r for r in result["cases"] if "falls_after_push_by" in r), None)
    if kick is not None:  # results written before it lack it
      lines.append(
        f"  {kick['name']}, falls after the kick by kind: "
        + ", ".join(f"{k} {100 * f:.1f}" for k, f in kick["falls_after_push_by"].items())
      )
      if "falls_after_push_by_direction" in kick:  # results written before it lack it
        lines.append(
          f"  {kick['name']}, falls after the kick by its direction against the heading: "
          + ", ".join(f"{k} {100 * f:.1f}" for k, f in kick["falls_after_push_by_direction"].items())
        )
    if "up_to_medium" in t:  # results written before it lack it
      u = t["up_to_medium"]
      over = ", ".join(u["over_limit"]) or "none"
      lines.append(
        f"up to L{u['level']}: worst falls {100 * u['worst']:.1f} % ({u['worst_at']}); "
        f"kinds over {100 * u['limit']:.0f} %: {over}"
      )
  p = result["passed"]
  lines.append("targets: " + ", ".join(f"{k} {'met' if v else 'NOT met'}" for k, v in p.items() if k != "walks"))
  paper = result.get("terrain", {}).get("paper_kinds")
  if paper:  # the same verdict on the paper's terrain alone
    pp = paper["passed"]
    missed = ", ".join(k for k, v in pp.items() if k != "walks" and not v) or "none"
    lines.append(
      f"on the paper's kinds alone ({', '.join(paper['kinds'])}; the kick over every kind): "
      f"walks {'yes' if pp['walks'] else 'no'}, targets not met: {missed}"
    )
  lines.append(f"walks: {'yes' if p['walks'] else 'no'}")
  return "\n".join(lines)
