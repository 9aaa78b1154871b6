"""Rollout recordings: `catwarp eval --record FILE` writes one, `catwarp view --replay FILE` plays it
back with no simulator (numpy and viser alone).

A recording is one compressed npz: the scene's shapes (catwarp.scene.SceneGeometry), and per policy
step t and recorded world w the bodies' poses and the viewer's signals (catwarp.readouts):
  xpos (T, W, nbody, 3) float32, m        xquat (T, W, nbody, 4) float32, w x y z
  signals (T, W, S) float32               signal_names / signal_groups (S,)
  offsets (W, 3): where each world is drawn relative to its simulated place
  meta: JSON text (task, checkpoint, dt, catwarp version)
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import zipfile

import numpy as np

from catwarp.scene import SceneGeometry

FORMAT = 1


class RecordingError(ValueError):
  """A file that is not a readable catwarp recording."""


@dataclasses.dataclass
class Recording:
  geometry: SceneGeometry
  dt: float
  """Seconds per recorded step (the policy step)."""
  xpos: np.ndarray
  xquat: np.ndarray
  signals: np.ndarray
  signal_names: tuple[str, ...]
  signal_groups: tuple[str, ...]
  offsets: np.ndarray
  meta: dict

  @property
  def steps(self) -> int:
    return int(self.xpos.shape[0])

  @property
  def nworld(self) -> int:
    return int(self.xpos.shape[1])

  def save(self, path: str | pathlib.Path) -> pathlib.Path:
    """Written atomically (a temporary file, then a rename); an OSError (a full disk) becomes a
    ValueError naming --record, with no partial file left."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.npz")
    arrays = {
      "format": np.array(FORMAT),
      "dt": np.array(self.dt),
      "xpos": self.xpos.astype(np.float32),
      "xquat": self.xquat.astype(np.float32),
      "signals": self.signals.astype(np.float32),
      "signal_names": np.array(self.signal_names),
      "signal_groups": np.array(self.signal_groups),
      "offsets": np.asarray(self.offsets, np.float32),
      "meta": np.array(json.dumps(self.meta)),
      **self.geometry.to_arrays(),
    }
    try:
      with open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)
      tmp.replace(path)
    except OSError as e:  # a full disk: no partial file is left, and the error names the option
      tmp.unlink(missing_ok=True)
      raise ValueError(f"--record {path}: the recording could not be written ({e.strerror or e})") from None
    except BaseException:
      tmp.unlink(missing_ok=True)
      raise
    return path

  @classmethod
  def load(cls, path: str | pathlib.Path) -> Recording:
    path = pathlib.Path(path)
    if not path.is_file():
      raise RecordingError(f"--replay {path}: no such file")
    try:
      with np.load(path, allow_pickle=False) as z:
        if int(z["format"]) != FORMAT:
          raise RecordingError(f"--replay {path}: recording format {int(z['format'])}, this catwarp reads {FORMAT}")
        rec = cls(
          geometry=SceneGeometry.from_arrays(z),
          dt=float(z["dt"]),
          xpos=z["xpos"],
          xquat=z["xquat"],
          signals=z["signals"],
          signal_names=tuple(str(s) for s in z["signal_names"]),
          signal_groups=tuple(str(s) for s in z["signal_groups"]),
          offsets=z["offsets"],
          meta=json.loads(str(z["meta"])),
        )
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as e:
      if isinstance(e, RecordingError):
        raise
      raise RecordingError(f"--replay {path}: not a catwarp recording ({type(e).__name__}: {e})") from None
    t, w = rec.xpos.shape[:2]
    if (
      rec.xquat.shape[:2] != (t, w) or rec.signals.shape[:2] != (t, w) or rec.signals.shape[2] != len(rec.signal_names)
    ):
      raise RecordingError(f"--replay {path}: its arrays disagree in shape")
    if t < 1:
      raise RecordingError(f"--replay {path}: it holds no step")
    return rec


class Recorder:
  """Collects the first `nshow` worlds of `env` after each step: poses from MuJoCo-Warp's Data
  (xpos, xquat) and `reader`'s signals (a catwarp.readouts.SignalReader)."""

  def __init__(
    self, env, reader, geometry: SceneGeometry, offsets: np.ndarray, meta: dict, max_steps: int | None = None
  ):
    self.env, self.reader, self.geometry, self.meta = env, reader, geometry, meta
    self.nshow, self.offsets, self.max_steps = reader.nshow, np.asarray(offsets, np.float32), max_steps
    self.xpos: list[np.ndarray] = []
    self.xquat: list[np.ndarray] = []
    self.signals: list[np.ndarray] = []

  def capture(self, signals: np.ndarray | None = None) -> None:
    """Append the current step (signals: reader.read()'s, when the caller has read them already)."""
    if self.max_steps is not None and len(self.xpos) >= self.max_steps:
      return
    d, k = self.env.d, self.nshow
    with self.env.scoped():
      self.xpos.append(d.xpos.numpy()[:k].copy())
      self.xquat.append(d.xquat.numpy()[:k].copy())
    self.signals.append(self.reader.read() if signals is None else signals)

  def recording(self) -> Recording:
    if not self.xpos:
      raise RecordingError("the recording holds no step")
    return Recording(
      geometry=self.geometry,
      dt=float(self.env.policy_dt),
      xpos=np.stack(self.xpos),
      xquat=np.stack(self.xquat),
      signals=np.stack(self.signals),
      signal_names=self.reader.names,
      signal_groups=tuple(s.group for s in self.reader.signals),
      offsets=self.offsets,
      meta=self.meta,
    )


def recorder_for(env, nshow: int, meta: dict, spacing: float = 2.0) -> Recorder:
  """A Recorder of env's first nshow worlds, drawn as the live viewer draws them."""
  from catwarp.readouts import SignalReader
  from catwarp.scene import display_offsets, task_geometry

  nshow = min(nshow, env.nworld)
  meta = {"task": env.task.name, "dt": env.policy_dt, **meta}
  return Recorder(env, SignalReader(env, nshow), task_geometry(env), display_offsets(env, nshow, spacing), meta)
