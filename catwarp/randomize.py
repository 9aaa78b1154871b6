"""Domain randomisation per world through batched MuJoCo-Warp Model fields (paper Sec. V-A: torso
mass and centre of mass, ground friction, motor strength, Kp and Kd). The fields get one row per
world when the env is built (Task.batched_fields); randomize() writes them in place, so the
captured step graph, which reads those arrays, stays valid, and then recomputes the constants that
depend on the masses (mujoco_warp.set_const)."""

from __future__ import annotations

import dataclasses

import mujoco
import mujoco_warp as mjw
import numpy as np

from catwarp.config import require, require_finite

FIELDS = (
  "body_mass", "body_ipos", "geom_friction", "actuator_gainprm", "actuator_biasprm",
  "body_subtreemass", "body_invweight0", "dof_invweight0", "actuator_acc0",
)  # fmt: skip
"""The Model fields a randomised task batches per world: those it draws, then those set_const
derives from the masses (subtree masses, which the centre-of-mass pass divides by, and the inverse
weights the constraint solver scales its regularisation with)."""


@dataclasses.dataclass
class RandomizeConfig:
  """Per-world physical parameters, drawn uniformly from each range at the start (and by
  randomize()). A range (1, 1) or (0, 0) leaves that parameter as modelled."""

  enabled: bool = True
  """Randomise at all (off: every world is the modelled robot)."""
  base_mass_add: tuple[float, float] = (-1.0, 3.0)
  """Mass added to the base (torso) body, kg."""
  base_com_shift: float = 0.03
  """Largest shift of the base's centre of mass along each axis, m."""
  friction: tuple[float, float] = (0.4, 1.25)
  """Sliding friction of every geom (the ground's and the robot's: a contact takes the larger)."""
  motor_strength: tuple[float, float] = (0.9, 1.1)
  """Scale of every actuator's force (Kp and Kd together)."""
  kp_scale: tuple[float, float] = (0.9, 1.1)
  """Scale of every actuator's stiffness Kp."""
  kd_scale: tuple[float, float] = (0.9, 1.1)
  """Scale of every actuator's damping Kd."""

  def validate(self) -> None:
    require_finite(self, "randomize")
    for name in ("base_mass_add", "friction", "motor_strength", "kp_scale", "kd_scale"):
      lo, hi = getattr(self, name)
      require(lo <= hi, "randomize", name, "must be (lo, hi) with lo <= hi", (lo, hi))
    for name in ("friction", "motor_strength", "kp_scale", "kd_scale"):
      require(getattr(self, name)[0] > 0, "randomize", name, "must be > 0", getattr(self, name))
    require(
      0 <= self.base_com_shift <= 0.5, "randomize", "base_com_shift", "must lie in [0, 0.5] m", self.base_com_shift
    )


def randomize(cfg: RandomizeConfig, mjm: mujoco.MjModel, m: mjw.Model, d: mjw.Data, base_body: int, seed: int) -> dict:
  """Draw every world's parameters (nworld = d.nworld) and write them into m's batched fields in
  place; returns them as numpy arrays (base_mass_add (N,), base_com (N, 3), friction (N,),
  motor_strength, kp_scale, kd_scale (N,)), or {} when disabled. The model's own values are the
  reference: drawing twice does not compound. Call it inside the env's scoped()."""
  n = d.nworld
  if not cfg.enabled:
    return {}
  base_mass = float(mjm.body_mass[base_body])
  require(
    base_mass + cfg.base_mass_add[0] > 0, "randomize", "base_mass_add",
    f"must keep the base's mass above 0 (it is {base_mass:.2f} kg as modelled)", cfg.base_mass_add,
  )  # fmt: skip
  rng = np.random.default_rng(seed)
  u = lambda r: rng.uniform(r[0], r[1], n)  # noqa: E731
  p = {
    "base_mass_add": u(cfg.base_mass_add),
    "base_com": rng.uniform(-cfg.base_com_shift, cfg.base_com_shift, (n, 3)),
    "friction": u(cfg.friction),
    "motor_strength": u(cfg.motor_strength),
    "kp_scale": u(cfg.kp_scale),
    "kd_scale": u(cfg.kd_scale),
  }
  mass = np.tile(mjm.body_mass, (n, 1))
  mass[:, base_body] += p["base_mass_add"]
  ipos = np.tile(mjm.body_ipos, (n, 1, 1))
  ipos[:, base_body] += p["base_com"]
  friction = np.tile(mjm.geom_friction, (n, 1, 1))
  friction[:, :, 0] = p["friction"][:, None]
  gain = np.tile(mjm.actuator_gainprm, (n, 1, 1))
  bias = np.tile(mjm.actuator_biasprm, (n, 1, 1))
  kp, kd = p["motor_strength"] * p["kp_scale"], p["motor_strength"] * p["kd_scale"]
  gain[:, :, 0] *= kp[:, None]  # position actuator: force = kp ctrl - kp q - kd qdot
  bias[:, :, 1] *= kp[:, None]
  bias[:, :, 2] *= kd[:, None]
  for name, value in (("body_mass", mass), ("body_ipos", ipos), ("geom_friction", friction),
                      ("actuator_gainprm", gain), ("actuator_biasprm", bias)):  # fmt: skip
    getattr(m, name).assign(value.astype(np.float32))
  mjw.set_const(m, d)  # subtree masses, inverse weights, ... of the new masses
  return p
