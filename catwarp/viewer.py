"""Browser viewer (viser): `catwarp view --checkpoint RUN` steps a policy live, `catwarp view --replay
FILE` plays a recording back (catwarp/recording.py) with no simulator.

The page shows the robots as their package's meshes (colliders on a toggle), the ground as an
infinite grid or the terrain's tiles, and the task's own bodies (the box and its pillars). The
camera follows the chosen world. The side panel holds the controls (pause, step, reset, speed, the
command sliders or training's sampling, a push, the terrain level, a draggable box target) and the
live plots: the reward and its terms, each constraint's c / c_max, CaT's delta per world, the
tracking, the real-time factor.

Threads: viser calls the GUI callbacks on its own threads; they only queue work (`_later`) that the
loop runs between two policy steps, so the env is only ever touched by the loop's thread. Each frame
moves every shape of every world with one batched update per shape: host work does not grow with
a loop over worlds.
"""

from __future__ import annotations

import collections
import dataclasses
import threading
import time
from collections.abc import Callable

import numpy as np

from catwarp.scene import LAYERS, SceneGeometry, display_offsets

PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
           "#17becf")  # fmt: skip
HISTORY_S = 8.0
"""Seconds of history in the plots."""
PLOT_HZ = 8.0
"""Plot refreshes per second of wall time."""


def check_port(port: int) -> None:
  if not 1 <= port <= 65535:
    raise ValueError(f"--port must lie in 1..65535, got {port}")


def open_server(host: str, port: int):
  """A viser server on `port`, or on the next free one (viser's choice): url(server) says which."""
  import viser

  check_port(port)
  return viser.ViserServer(host=host, port=port, verbose=False)


def url(server) -> str:
  """The address the server actually bound (not always the port asked for)."""
  return f"http://localhost:{server.get_port()}"


class SceneView:
  """The shapes of a SceneGeometry for `nworld` worlds in a viser scene: one batched mesh per shape,
  instanced once per world, shown at its world's pose plus `offsets` (nworld, 3)."""

  def __init__(self, server, geometry: SceneGeometry, offsets: np.ndarray):
    self.server, self.geometry = server, geometry
    self.offsets = np.asarray(offsets, np.float32)
    n = len(self.offsets)
    scene = server.scene
    scene.set_up_direction("+z")
    if not geometry.statics:  # flat ground: an infinite grid (a terrain's tiles are their own ground)
      scene.add_grid("/ground", width=60.0, height=60.0, cell_size=0.5, section_size=2.0, infinite_grid=True,
                     fade_distance=40.0, plane_color=(196, 202, 210), plane_opacity=1.0,
                     cell_color=(170, 176, 186), section_color=(120, 126, 138))  # fmt: skip
    for i, s in enumerate(geometry.statics):
      scene.add_mesh_simple(f"/static/{i}", s.vertices, s.faces, color=s.color, flat_shading=True)
    ident = np.tile(np.array([1.0, 0.0, 0.0, 0.0], np.float32), (n, 1))
    self.layer_visible = {layer: layer == "visual" for layer in LAYERS}
    self.handles = []
    for i, s in enumerate(geometry.shapes):
      h = scene.add_batched_meshes_simple(
        f"/{s.layer}/{i}", s.vertices, s.faces, batched_wxyzs=ident, batched_positions=self.offsets.copy(),
        batched_colors=s.color, lod="off", visible=self.layer_visible[s.layer],
      )  # fmt: skip
      self.handles.append((s.layer, s.body, h))
    self._last: tuple[np.ndarray, np.ndarray] | None = None

  def set_poses(self, xpos: np.ndarray, xquat: np.ndarray) -> None:
    """xpos (nworld, nbody, 3), xquat (nworld, nbody, 4): every shown layer's shapes, batched."""
    self._last = (xpos, xquat)
    with self.server.atomic():
      for layer, b, h in self.handles:
        if self.layer_visible[layer]:
          h.batched_positions = (xpos[:, b] + self.offsets).astype(np.float32)
          h.batched_wxyzs = xquat[:, b].astype(np.float32)

  def show_layer(self, layer: str, visible: bool) -> None:
    self.layer_visible[layer] = visible
    for lay, _, h in self.handles:
      if lay == layer:
        h.visible = visible
    if self._last is not None:
      self.set_poses(*self._last)

  def world_points(self, xpos: np.ndarray, body: int = 1) -> np.ndarray:
    """(nworld, 3) where body `body` (the base) of every world is drawn."""
    return xpos[:, body] + self.offsets


class Camera:
  """Keeps every client's camera on a moving point, smoothly (time constant `tau` s), the user's
  own orbit and zoom kept; a client that connects is framed on the point first. frame() shows a
  set of points (fit all)."""

  def __init__(self, server, tau: float = 0.35, distance: float = 3.0):
    self.server, self.tau, self.distance = server, tau, distance
    self.point: np.ndarray | None = None
    self.last = time.perf_counter()
    self.framed: set[int] = set()  # clients whose camera was placed once

  @staticmethod
  def _place(client, centre: np.ndarray, distance: float) -> bool:
    """Look at `centre` from `distance` m (behind and to the side); False while the client has not
    reported its camera yet (viser cannot move it before)."""
    try:
      client.camera.position  # noqa: B018  (raises until the client's first camera report)
    except AssertionError:
      return False
    with client.atomic():
      client.camera.look_at = centre
      client.camera.position = centre + np.array([-0.7, -0.55, 0.35]) * distance
      client.camera.look_at = centre
    return True

  def follow(self, target: np.ndarray) -> None:
    now = time.perf_counter()
    target = np.asarray(target, np.float64)
    alpha = 1.0 if self.point is None else 1.0 - np.exp(-(now - self.last) / self.tau)
    self.last = now
    new = target.copy() if self.point is None else self.point + alpha * (target - self.point)
    shift = np.zeros(3) if self.point is None else new - self.point
    self.point = new
    for cid, client in self.server.get_clients().items():
      if cid not in self.framed:
        if self._place(client, new, self.distance):
          self.framed.add(cid)
      elif np.any(shift):
        client.camera.position = client.camera.position + shift  # moves look_at with it

  def frame(self, points: np.ndarray) -> None:
    """Look at the centre of `points` (k, 3) from far enough to see them all."""
    centre = points.mean(0)
    radius = float(np.linalg.norm(points - centre, axis=1).max()) if len(points) > 1 else 0.0
    self.point = centre.copy()
    for client in self.server.get_clients().values():
      self._place(client, centre, max(self.distance, 2.2 * radius + 2.0))


class Panels:
  """uPlot charts of the signals, one per group, for the followed world (delta: one line per world)."""

  def __init__(self, server, names: tuple[str, ...], groups: tuple[str, ...], nworld: int, dt: float):
    from viser import uplot

    self.server, self.names, self.nworld, self.dt = server, names, nworld, dt
    self.steps = max(2, int(HISTORY_S / dt))
    self.t: collections.deque = collections.deque(maxlen=self.steps)
    self.rows: collections.deque = collections.deque(maxlen=self.steps)  # (nworld, S) each
    self.groups: dict[str, list[int]] = {}
    for i, g in enumerate(groups):
      self.groups.setdefault(g, []).append(i)
    self.delta = names.index("delta") if "delta" in names else None
    self.plots = {}
    folder = server.gui.add_folder("Plots")
    with folder:
      for g, cols in self.groups.items():
        if g == "cat":  # delta of every shown world
          series = tuple(
            uplot.Series(label=f"world {w}", stroke=PALETTE[w % len(PALETTE)], width=1.5) for w in range(nworld)
          )
          title = "CaT: delta per world"
        else:
          series = tuple(
            uplot.Series(label=names[c], stroke=PALETTE[k % len(PALETTE)], width=1.5) for k, c in enumerate(cols)
          )
          title = {"reward": "reward and its weighted terms", "metrics": "task metrics", "tracking": "command and base velocity",
                   "constraints": "constraints: c / c_max (what enters delta)",
                   "c_max": "c_max per constraint (what delta scales c by)"}.get(g, g)  # fmt: skip
        empty = (np.zeros(2),) + tuple(np.zeros(2) for _ in series)
        self.plots[g] = server.gui.add_uplot(
          data=empty, series=(uplot.Series(label="t (s)"),) + series, title=title, aspect=1.6,
          scales={"x": {"time": False}}, legend={"show": True},
        )  # fmt: skip
    self.last = 0.0

  def clear(self) -> None:
    self.t.clear()
    self.rows.clear()

  def push(self, t: float, values: np.ndarray) -> None:
    """One step's signals, (nworld, S)."""
    self.t.append(t)
    self.rows.append(values)

  def set_history(self, t: np.ndarray, values: np.ndarray) -> None:
    """The whole visible history at once (a replay's scrubbing): t (k,), values (k, nworld, S)."""
    self.clear()
    for a, b in zip(t[-self.steps :], values[-self.steps :]):
      self.push(float(a), b)

  def refresh(self, world: int, force: bool = False) -> None:
    now = time.perf_counter()
    if len(self.t) < 2 or (not force and now - self.last < 1.0 / PLOT_HZ):
      return
    self.last = now
    t = np.fromiter(self.t, np.float64)
    rows = np.stack(self.rows)  # (k, nworld, S)
    for g, cols in self.groups.items():
      if g == "cat":
        ys = tuple(rows[:, w, self.delta].astype(np.float64) for w in range(self.nworld))
      else:
        ys = tuple(rows[:, world, c].astype(np.float64) for c in cols)
      self.plots[g].data = (t, *ys)


@dataclasses.dataclass
class Controls:
  """What the page's controls ask for, read by the loop."""

  paused: bool = False
  steps: int = 0
  """Single steps asked for while paused."""
  speed: float = 1.0
  world: int = 0
  follow: bool = True


class Viewer:
  """What the live viewer and the replay share: the scene, the camera, the plots and the run controls."""

  def __init__(self, server, geometry: SceneGeometry, offsets: np.ndarray, names, groups, dt: float):
    self.server, self.dt = server, dt
    self.nworld = len(offsets)
    self.scene = SceneView(server, geometry, offsets)
    self.camera = Camera(server)
    self.ctl = Controls()
    self.lock = threading.Lock()
    self.queue: list[Callable[[], None]] = []
    self.stopped = threading.Event()
    gui = server.gui
    with gui.add_folder("Run"):
      self.pause_button = gui.add_button("Pause")
      self.step_button = gui.add_button("Step")
      self.reset_button = gui.add_button("Reset")
      self.speed = gui.add_slider("Speed", min=0.1, max=4.0, step=0.1, initial_value=1.0)
      self.clock = gui.add_text("Sim time (s)", initial_value="0.00", disabled=True)
      self.rtf = gui.add_text("Real-time factor", initial_value="-", disabled=True)
    with gui.add_folder("View"):
      self.world_slider = gui.add_slider("Follow world", min=0, max=max(self.nworld - 1, 1), step=1, initial_value=0,
                                         disabled=self.nworld == 1)  # fmt: skip
      self.follow_box = gui.add_checkbox("Camera follows", initial_value=True)
      self.fit_button = gui.add_button("Fit all")
      self.layer_boxes = {layer: gui.add_checkbox(f"Show {layer}", initial_value=layer == "visual") for layer in LAYERS}
    self.pause_button.on_click(lambda _: self._toggle_pause())
    self.step_button.on_click(lambda _: self._step_once())
    self.speed.on_update(lambda _: setattr(self.ctl, "speed", float(self.speed.value)))
    self.world_slider.on_update(lambda _: setattr(self.ctl, "world", int(self.world_slider.value)))
    self.follow_box.on_update(lambda _: setattr(self.ctl, "follow", bool(self.follow_box.value)))
    self.fit_button.on_click(lambda _: self._later(self._fit_all))
    for layer, box in self.layer_boxes.items():
      box.on_update(lambda _, layer=layer, box=box: self._later(lambda: self.scene.show_layer(layer, bool(box.value))))
    self._signals = (names, groups)
    self.panels: Panels | None = None  # added by add_panels(), after a subclass's own controls
    self._wall = collections.deque(maxlen=64)  # (wall s, sim s) pairs: the real-time factor
    self._points: np.ndarray | None = None

  def add_panels(self) -> None:
    """The plots, below every control."""
    self.panels = Panels(self.server, *self._signals, self.nworld, self.dt)

  # -- controls ---------------------------------------------------------------------------------------

  def _later(self, fn: Callable[[], None]) -> None:
    """Run fn on the loop's thread before its next step (GUI callbacks come on viser's threads)."""
    with self.lock:
      self.queue.append(fn)

  def _drain(self) -> None:
    with self.lock:
      work, self.queue = self.queue, []
    for fn in work:
      fn()

  def _toggle_pause(self) -> None:
    self.ctl.paused = not self.ctl.paused
    self.pause_button.label = "Play" if self.ctl.paused else "Pause"

  def _step_once(self) -> None:
    if not self.ctl.paused:
      self._toggle_pause()
    self.ctl.steps += 1

  def _fit_all(self) -> None:
    if self._points is not None:
      self.ctl.follow = False
      self.follow_box.value = False
      self.camera.frame(self._points)

  # -- frames -----------------------------------------------------------------------------------------

  def show(self, t: float, xpos: np.ndarray, xquat: np.ndarray) -> None:
    """Draw one frame: poses, camera, clock and real-time factor."""
    self.scene.set_poses(xpos, xquat)
    self._points = self.scene.world_points(xpos)
    if self.ctl.follow:
      self.camera.follow(self._points[min(self.ctl.world, self.nworld - 1)] * [1.0, 1.0, 0.0] + [0.0, 0.0, 0.6])
    self.clock.value = f"{t:.2f}"
    now = time.perf_counter()
    self._wall.append((now, t))
    if len(self._wall) > 8 and now - self._wall[0][0] > 0.25:
      (w0, s0), (w1, s1) = self._wall[0], self._wall[-1]
      self.rtf.value = f"{(s1 - s0) / (w1 - w0):.2f}"

  def pace(self, deadline: float) -> float:
    """Sleep until `deadline` (perf_counter s); the next one, one step of wall time at the chosen
    speed later, never in the past: a slow step delays the rest instead of bursting to catch up."""
    now = time.perf_counter()
    if deadline > now:
      time.sleep(deadline - now)
      now = deadline
    return max(deadline, now) + self.dt / max(self.ctl.speed, 1e-3)

  def stop(self) -> None:
    """Make run() return after its current step (from any thread)."""
    self.stopped.set()

  def wait_while_paused(self) -> bool:
    """True when a step may run now (playing, or a single step asked for); sleeps briefly if not."""
    self._drain()
    if not self.ctl.paused:
      return True
    if self.ctl.steps > 0:
      self.ctl.steps -= 1
      return True
    time.sleep(0.02)
    return False


class LiveViewer(Viewer):
  """Steps `env` with `policy`'s mean action and shows its first `nshow` worlds (env.nworld of them
  when the env is made for viewing). Flat worlds are drawn side by side in lanes `spacing` m apart;
  on a terrain every world is drawn where it walks. A Commanded task tracks `command` in every
  world (None: commands sampled as in training) until the page's sliders say otherwise."""

  def __init__(self, server, env, policy, spacing: float = 2.0, command: tuple[float, ...] | None = None):
    from catwarp.capabilities import Commanded, Targeted, TiledTerrain
    from catwarp.readouts import SignalReader
    from catwarp.scene import task_geometry

    self.env, self.policy = env, policy
    task = env.task
    self.terrain = isinstance(task, TiledTerrain)
    self.geometry = task_geometry(env)
    offsets = display_offsets(env, env.nworld, spacing)
    self.reader = SignalReader(env, env.nworld)
    super().__init__(server, self.geometry, offsets, self.reader.names, tuple(s.group for s in self.reader.signals),
                     env.policy_dt)  # fmt: skip
    self.reset_button.on_click(lambda _: self._later(self.reset))
    self.t = 0.0
    gui = server.gui
    if isinstance(task, Commanded):
      lo, hi = task.command_range()
      with gui.add_folder("Command"):
        self.sample_box = gui.add_checkbox("Sample as in training", initial_value=command is None)
        start = np.zeros(3) if command is None else np.asarray(command, np.float64)
        self.command_sliders = []
        for k, label in enumerate(("v_x (m/s)", "v_y (m/s)", "w_z (rad/s)")):
          a, b = float(min(lo[k], start[k], 0.0)), float(max(hi[k], start[k], 0.0))
          s = gui.add_slider(label, min=a, max=b, step=0.05, initial_value=float(start[k]))
          s.on_update(lambda e: self._later(lambda: self._command_from_sliders(by_user=e.client is not None)))
          self.command_sliders.append(s)
        self.sample_box.on_update(lambda _: self._later(self._command_from_sliders))
      if command is not None:
        self._command_from_sliders()
    with gui.add_folder("Disturb"):
      self.push_speed = gui.add_slider("Push (m/s)", min=0.2, max=2.0, step=0.1, initial_value=1.0)
      self.push_button = gui.add_button("Push the followed robot")
      self.push_button.on_click(lambda _: self._later(self.push))
    if self.terrain:
      nrow = int(task.grid.nrow)
      with gui.add_folder("Terrain"):
        self.curriculum_box = gui.add_checkbox("Levels as in training", initial_value=True)
        self.level_slider = gui.add_slider("Level", min=0, max=max(nrow - 1, 1), step=1, initial_value=0)
        self.level_slider.on_update(lambda _: self._later(self._set_level))
        self.curriculum_box.on_update(lambda _: self._later(self._set_level))
    self.target_control = None
    if isinstance(task, Targeted):
      with gui.add_folder("Target"):
        gui.add_markdown("Drag the gizmo to move the followed world's target pillar.")
      self.target_control = server.scene.add_transform_controls(
        "/target", scale=0.4, disable_rotations=True, disable_sliders=True, active_axes=(True, True, False)
      )
      self.target_control.on_update(lambda _: self._later(self._move_target))
      self._place_target_control()
    self.add_panels()

  # -- actions (on the loop's thread) -------------------------------------------------------------------

  def _command_from_sliders(self, by_user: bool = False) -> None:
    """Every world tracks the sliders' command now, or goes back to sampling; a user moving a
    slider turns the sampling off."""
    task, io = self.env.task, self.env.io
    if by_user and self.sample_box.value:
      self.sample_box.value = False  # its callback queues this again: the same command
    if self.sample_box.value:
      task.set_commands(io, None)
      return
    cmd = np.array([float(s.value) for s in self.command_sliders], np.float32)
    task.set_commands(io, np.tile(cmd, (self.env.nworld, 1)), now=True)
    self.env.task.observe(self.env.io, only_reset=False)  # the policy sees the new command this step

  def push(self) -> None:
    """Add a horizontal velocity of push_speed in a random direction to the followed robot's base."""
    w = min(self.ctl.world, self.env.nworld - 1)
    angle = np.random.default_rng().uniform(0, 2 * np.pi)
    with self.env.scoped():
      qvel = self.env.d.qvel.numpy()
      qvel[w, :2] += float(self.push_speed.value) * np.array([np.cos(angle), np.sin(angle)])
      self.env.d.qvel.assign(qvel)

  def _set_level(self) -> None:
    task, io = self.env.task, self.env.io
    if self.curriculum_box.value:
      task.set_tiles(io, None)
    else:
      task.set_tiles(io, np.full(self.env.nworld, int(self.level_slider.value), np.int32))
    self.reset()

  def _move_target(self) -> None:
    w = min(self.ctl.world, self.env.nworld - 1)
    xy = np.asarray(self.target_control.position, np.float64)[:2] - self.scene.offsets[w, :2]
    self.env.task.move_targets(self.env.io, xy[None], np.array([w]))
    self.env.task.observe(self.env.io, only_reset=False)

  def _place_target_control(self) -> None:
    if self.target_control is None:
      return
    w = min(self.ctl.world, self.env.nworld - 1)
    pos = self.env.task.targets(self.env.io)[w] + self.scene.offsets[w]
    self.target_control.position = (float(pos[0]), float(pos[1]), float(pos[2]))

  def reset(self) -> None:
    self.env.reset()
    self.t = 0.0
    self.panels.clear()
    self._place_target_control()

  # -- the loop ---------------------------------------------------------------------------------------

  def frame(self) -> None:
    with self.env.scoped():
      xpos, xquat = self.env.d.xpos.numpy(), self.env.d.xquat.numpy()
    self.show(self.t, xpos, xquat)

  def run(self, seconds: float | None = None, realtime: bool = True) -> None:
    """Step and show until `seconds` of simulated time have passed (None: until interrupted)."""
    import torch

    obs = self.env.view("obs")
    done = self.env.view("done")
    self.frame()
    deadline = time.perf_counter()
    simulated = 0.0
    world = self.ctl.world
    while (seconds is None or simulated < seconds - 1e-9) and not self.stopped.is_set():
      if not self.wait_while_paused():
        if world != self.ctl.world:
          world = self.ctl.world
          self._place_target_control()
          self.panels.refresh(world, force=True)
        continue
      with torch.no_grad():
        self.env.step(self.policy.mu(obs))
      self.t += self.env.policy_dt
      simulated += self.env.policy_dt
      values = self.reader.read()
      self.panels.push(self.t, values)
      self.frame()
      if self.target_control is not None and bool(done[min(self.ctl.world, self.env.nworld - 1)]):
        self._place_target_control()  # a reset placed a new target
      world = self.ctl.world
      self.panels.refresh(world)
      if realtime:
        deadline = self.pace(deadline)


class ReplayViewer(Viewer):
  """Plays a Recording back: the same scene and plots, a time slider to scrub, no simulator."""

  def __init__(self, server, recording):
    self.rec = recording
    super().__init__(server, recording.geometry, recording.offsets, recording.signal_names, recording.signal_groups,
                     recording.dt)  # fmt: skip
    self.reset_button.on_click(lambda _: self._later(lambda: self.seek(0)))
    with server.gui.add_folder("Replay"):
      self.time_slider = server.gui.add_slider("Step", min=0, max=max(recording.steps - 1, 1), step=1, initial_value=0)
      self.loop_box = server.gui.add_checkbox("Loop", initial_value=True)
    self.time_slider.on_update(lambda _: self._later(lambda: self.seek(int(self.time_slider.value), from_slider=True)))
    self.k = 0
    self.add_panels()

  def seek(self, k: int, from_slider: bool = False) -> None:
    """Show recorded step k (and the plots' history up to it)."""
    self.k = int(np.clip(k, 0, self.rec.steps - 1))
    if not from_slider:
      self.time_slider.value = self.k
    r = self.rec
    self.show((self.k + 1) * r.dt, r.xpos[self.k], r.xquat[self.k])
    lo = max(0, self.k + 1 - self.panels.steps)
    self.panels.set_history((np.arange(lo, self.k + 1) + 1) * r.dt, r.signals[lo : self.k + 1])
    self.panels.refresh(self.ctl.world, force=True)

  def run(self, seconds: float | None = None) -> None:
    """Play (looping unless told not to) for `seconds` of wall time, None: until interrupted."""
    start = time.perf_counter()
    deadline = start
    self.seek(0)
    while (seconds is None or time.perf_counter() - start < seconds) and not self.stopped.is_set():
      if not self.wait_while_paused():
        continue
      nxt = self.k + 1
      if nxt >= self.rec.steps:
        if not self.loop_box.value:
          if not self.ctl.paused:
            self._toggle_pause()
          continue
        nxt = 0
      self.seek(nxt)
      deadline = self.pace(deadline)
