"""The symmetry loss (paper Sec. IV-D, Eq. 5-6): M_s and M_a mirror a state and an action about the
robot's sagittal plane (the base frame's x-z plane), and

  L_sym = E ||mu(s) - M_a(mu(M_s(s)))||_2,   L = L_PPO + beta L_sym   (--ppo.symmetry-coef beta).

Both maps are signed permutations, `Mirror`: mirrored[i] = sign[i] x[perm[i]], one gather and one
product on the device. A task builds its own from its layout (the Mirrored capability): each block
of its observation says where its mirror image comes from (`BlockMirror`), and the joints come from
the robot (`joint_mirror`): the joint on the other side (RobotDescription.mirror_name), with the
sign of its angle, read from the model's joint axes.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import torch

MIRROR_XZ = np.diag([1.0, -1.0, 1.0])
"""The reflection through the sagittal plane (y -> -y), in the base frame."""
VECTOR = (1.0, -1.0, 1.0)
"""How a polar vector's components (a position, a linear velocity, gravity) mirror."""
AXIAL = (-1.0, 1.0, -1.0)
"""How an axial vector's components (an angular velocity) mirror."""


@dataclasses.dataclass(frozen=True)
class BlockMirror:
  """Where block `name`'s mirror image comes from: element k of the mirrored block is
  sign[k] x source[index[k]] (source: another block of the same size, or the block itself)."""

  source: str
  index: tuple[int, ...]
  sign: tuple[float, ...]


@dataclasses.dataclass(frozen=True)
class Mirror:
  """M_s and M_a of Eq. 5 as signed permutations of the observation (nobs,) and action (na,)."""

  obs_perm: np.ndarray
  obs_sign: np.ndarray
  act_perm: np.ndarray
  act_sign: np.ndarray

  def __post_init__(self):
    for name, perm, sign in (("observation", self.obs_perm, self.obs_sign), ("action", self.act_perm, self.act_sign)):
      n = len(perm)
      if sorted(perm.tolist()) != list(range(n)) or len(sign) != n:
        raise ValueError(f"the {name} mirror is not a signed permutation of its {n} entries")
      if not (np.array_equal(perm[perm], np.arange(n)) and np.array_equal(sign * sign[perm], np.ones(n))):
        raise ValueError(f"the {name} mirror is not its own inverse: mirroring twice must give the input back")

  def on(self, device) -> TorchMirror:
    return TorchMirror(self, device)


class TorchMirror:
  """A Mirror's maps as device tensors: obs(x) and act(x) for (..., nobs) and (..., na) tensors."""

  def __init__(self, mirror: Mirror, device):
    t = lambda a, dt: torch.as_tensor(np.asarray(a), dtype=dt, device=device)  # noqa: E731
    self.obs_perm, self.obs_sign = t(mirror.obs_perm, torch.long), t(mirror.obs_sign, torch.float32)
    self.act_perm, self.act_sign = t(mirror.act_perm, torch.long), t(mirror.act_sign, torch.float32)

  def obs(self, x: torch.Tensor) -> torch.Tensor:
    return x[..., self.obs_perm] * self.obs_sign

  def act(self, x: torch.Tensor) -> torch.Tensor:
    return x[..., self.act_perm] * self.act_sign


def joint_mirror(mjm: mujoco.MjModel, joints: tuple[str, ...], mirror_name) -> tuple[np.ndarray, np.ndarray]:
  """(perm, sign) over `joints` (hinges of mjm): joint k's mirror image is sign[k] q[perm[k]], perm
  pointing at the joint mirror_name names on the other side. A hinge about axis a becomes one
  about M a, turned the other way (rotations are axial vectors): its sign is -(M a) . a', a' the
  other joint's axis, in frames that mirror into each other (+1 for a pitch, -1 for a roll or a
  yaw). A joint with no mirror among `joints` is an error."""
  index = {j: k for k, j in enumerate(joints)}
  perm, sign = np.zeros(len(joints), np.int64), np.zeros(len(joints))
  for k, j in enumerate(joints):
    other = mirror_name(j)
    if other not in index:
      raise ValueError(f"joint {j}'s mirror image {other!r} is not among the policy's joints")
    perm[k] = index[other]
    a, b = mjm.jnt_axis[mjm.joint(j).id], mjm.jnt_axis[mjm.joint(other).id]
    s = -float((MIRROR_XZ @ a) @ b)
    if abs(abs(s) - 1.0) > 1e-6:
      raise ValueError(f"joints {j} and {other} do not turn about mirrored axes ({a} and {b})")
    sign[k] = round(s)
  return perm, sign


def layout_mirror(layout, blocks: dict[str, BlockMirror]) -> tuple[np.ndarray, np.ndarray]:
  """(perm, sign) over a whole vector laid out by `layout` (kernels/layout.py's Layout) from each
  block's BlockMirror; a block without one is an error (a mirror that forgot a block would pass a
  block through unmirrored)."""
  missing = [t.name for t in layout.terms if t.name not in blocks]
  if missing:
    raise ValueError(f"no mirror for the observation blocks {', '.join(missing)}")
  perm, sign = np.zeros(layout.size, np.int64), np.zeros(layout.size)
  for t in layout.terms:
    b, off = blocks[t.name], layout.offset(t.name)
    if len(b.index) != t.size or len(b.sign) != t.size or layout[b.source].stop - layout[b.source].start != t.size:
      raise ValueError(f"the mirror of block {t.name} does not fit its size {t.size}")
    perm[off : off + t.size] = layout.offset(b.source) + np.asarray(b.index)
    sign[off : off + t.size] = b.sign
  return perm, sign


def same(name: str, signs) -> BlockMirror:
  """A block mirrored in place, component by component (a vector, a scalar angle)."""
  return BlockMirror(name, tuple(range(len(signs))), tuple(float(s) for s in signs))


def symmetry_loss(mu: torch.Tensor, mu_of_mirrored: torch.Tensor, mirror: TorchMirror, w: torch.Tensor) -> torch.Tensor:
  """Eq. 5 on a minibatch: the w-weighted mean over samples of ||mu - M_a(mu(M_s(s)))||_2 (B, na) ->
  (); the norm's square root is kept off 0 by 1e-12 so that its gradient stays finite."""
  d = mu - mirror.act(mu_of_mirrored)
  return (w * torch.sqrt(d.pow(2).sum(-1) + 1e-12)).sum() / w.sum().clamp_min(1.0)


def task_mirror(task, mjm: mujoco.MjModel, device, option: str = "--ppo.symmetry-coef") -> TorchMirror:
  """The task's Mirror on `device` for `option` (the symmetry loss, or an evaluation's
  --symmetrize); a ValueError naming the option when the task (the Mirrored capability) or its
  robot has none."""
  from catwarp.capabilities import Mirrored

  if not isinstance(task, Mirrored):
    raise ValueError(f"{option} needs a task with a mirror (M_s, M_a); {task.name} has none")
  try:
    return task.mirror(mjm).on(device)
  except ValueError as e:
    raise ValueError(f"{option}: {e}") from None


class Symmetrised:
  """A policy made mirror-symmetric at test time: mu_sym(s) = (mu(s) + M_a mu(M_s s)) / 2 for obs
  (N, nobs) -> (N, na). M_s and M_a are involutions, so M_a mu_sym(M_s s) = mu_sym(s) exactly: the
  symmetry that Eq. 5's loss asks of a trained policy, imposed on one trained without it (or with
  it, to see what is left). Two forward passes a step."""

  def __init__(self, policy, mirror: TorchMirror):
    self.policy, self.mirror = policy, mirror

  def mu(self, obs: torch.Tensor) -> torch.Tensor:
    return 0.5 * (self.policy.mu(obs) + self.mirror.act(self.policy.mu(self.mirror.obs(obs))))
