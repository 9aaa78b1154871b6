"""The per-step figures the viewer plots and a recording keeps: how each world is rewarded and how
close it is to each constraint, which is how one sees what CaT does.

For every shown world, each policy step:
  reward        the step's reward r_t (a task adds its weighted terms)
  metrics       every task metric meaningful in one world (Task.metrics with per_world: reward
                terms, tracking errors)
  constraints   per constraint term of the task's layout, max over its elements of c_i / c_max,i:
                the share of the worst violation seen that enters CaT's delta (0 when satisfied)
  c_max         per constraint term, the largest c_max,i of its elements (the moving average of
                each batch's largest violation that delta is scaled by; the same in every world)
  cat           delta, the probability that the step ends the episode (Eq. 2-3)
  task groups   a task's own (tasks/velocity.py: the command beside the measured base velocity)

A task adds groups by defining `viewer_signals()` -> tuple of Signal and `read_signals(env)` ->
(nworld, len) array (catwarp.capabilities.HasSignals); the viewer needs no edit.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from catwarp.capabilities import HasSignals


@dataclasses.dataclass(frozen=True)
class Signal:
  name: str
  group: str
  """The panel it is plotted in."""
  doc: str = ""


class SignalReader:
  """Reads every Signal of `env` for its first `nshow` worlds: `read()` -> (nshow, len(signals))."""

  def __init__(self, env, nshow: int):
    self.env, self.nshow = env, nshow
    task = env.task
    self.slices = list(task.layout.slices().items())
    self.metric_cols = [j for j, m in enumerate(task.metrics) if m.per_world]  # not a family's weighted columns
    own = tuple(task.viewer_signals()) if isinstance(task, HasSignals) else ()
    self.signals = (
      (Signal("reward", "reward", "r_t, the step's reward"),)
      + tuple(Signal(task.metrics[j].name, "metrics", task.metrics[j].doc) for j in self.metric_cols)
      + tuple(Signal(name, "constraints", f"max of c / c_max over {name}'s elements") for name, _ in self.slices)
      + tuple(Signal(f"c_max {name}", "c_max", f"largest c_max of {name}'s elements") for name, _ in self.slices)
      + (Signal("delta", "cat", "CaT's termination probability delta of the step"),)
      + own
    )
    self.names = tuple(s.name for s in self.signals)
    self._own = len(own)

  def groups(self) -> dict[str, list[int]]:
    """Signal columns by panel, in order of first appearance."""
    out: dict[str, list[int]] = {}
    for i, s in enumerate(self.signals):
      out.setdefault(s.group, []).append(i)
    return out

  @torch.no_grad()
  def read(self) -> np.ndarray:
    env, k = self.env, self.nshow
    c = env.view("c")[:k]
    c_max = env.view("c_max").clamp_min(1e-9)
    ratio = (c / c_max).clamp(0, 1)
    parts = [env.view("reward")[:k, None], env.view("metrics")[:k, self.metric_cols]]
    parts += [
      ratio[:, sl].amax(1, keepdim=True) if sl.stop > sl.start else torch.zeros_like(c[:, :1]) for _, sl in self.slices
    ]
    raw_max = env.view("c_max")
    parts += [
      (raw_max[sl].amax() if sl.stop > sl.start else raw_max.new_zeros(())).expand(k, 1) for _, sl in self.slices
    ]
    parts.append(env.view("delta")[:k, None])
    out = torch.cat(parts, 1).float().cpu().numpy()
    if self._own:
      out = np.concatenate([out, np.asarray(env.task.read_signals(env), np.float32)[:k]], 1)
    return out
