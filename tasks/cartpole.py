"""Cart-pole built with MjSpec: balance the pole while driving right, within a hard cart-position constraint.

The reward pulls the cart towards +x forever; only the CaT constraint |x| <= x_lim (p_max = 1) keeps
it on the rail, so a learner that succeeds has learnt from delta. Used by the CPU learning test.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import warp as wp

from catwarp.config import require, require_finite
from catwarp.env import TaskBuffers, TaskEntry
from catwarp.kernels import cartpole as cp_k
from catwarp.kernels.constraints import Layout, Term


@dataclasses.dataclass
class CartPoleConfig:
  """Cart-pole task."""

  x_lim: float = 0.5
  """Cart position limit of the hard constraint, m."""
  target_speed: float = 1.0
  """Cart speed the reward asks for, m/s (to the right)."""
  fall_angle: float = 0.6
  """|theta| beyond this (rad) ends the episode."""
  force_scale: float = 20.0
  """Newtons per unit action."""
  reset_noise: float = 0.05
  """Uniform reset noise on (x, theta, xdot, thetadot)."""

  def validate(self) -> None:
    require_finite(self, "cartpole")
    for name in ("x_lim", "force_scale"):
      require(getattr(self, name) > 0, "cartpole", name, "must be > 0", getattr(self, name))
    require(0 < self.fall_angle < np.pi / 2, "cartpole", "fall_angle", "must lie in (0, pi/2)", self.fall_angle)
    require(self.reset_noise >= 0, "cartpole", "reset_noise", "must be >= 0", self.reset_noise)


@dataclasses.dataclass
class CartPoleTaskConfig:
  """The option sections of the cartpole task."""

  cartpole: CartPoleConfig = dataclasses.field(default_factory=CartPoleConfig)
  """Rail limit, reward and reset of the cart-pole."""


class CartPoleTask:
  metrics = ()
  nconmax = 1
  njmax = 8
  num_actions = 1
  num_obs = 5
  num_critic_obs = 5
  action_clip = 3.0

  def __init__(self, cfg: CartPoleConfig | None = None):
    self.cfg = cfg or CartPoleConfig()
    self.cfg.validate()
    self.name = "cartpole"
    self.layout = Layout((Term("cart_position", 1, hard=True),))
    self.action_scale = self.cfg.force_scale

  def build_model(self) -> mujoco.MjModel:
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.01
    cart = spec.worldbody.add_body(name="cart")
    cart.add_joint(name="slider", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0], range=[-3, 3])
    cart.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.1, 0.05, 0.05], mass=1.0, contype=0, conaffinity=0)
    pole = cart.add_body(name="pole")
    pole.add_joint(name="hinge", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0], damping=0.01)
    pole.add_geom(
      type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0, 0, 0.6], size=[0.02, 0, 0], mass=0.2,
      contype=0, conaffinity=0,
    )  # fmt: skip
    act = spec.add_actuator(name="push", target="slider", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.gainprm[0] = 1.0
    spec.add_key(name="home", qpos=[0, 0], ctrl=[0])
    return spec.compile()

  def actuator_ids(self, mjm: mujoco.MjModel) -> np.ndarray:
    return np.array([0])

  def setup(self, io: TaskBuffers) -> None:
    pass

  def evaluate(self, io: TaskBuffers) -> None:
    c = self.cfg
    wp.launch(
      cp_k.cartpole_evaluate_kernel,
      io.nworld,
      inputs=[c.x_lim, c.target_speed, c.fall_angle, io.d.qpos, io.d.qvel, io.reward, io.c, io.terminated],
    )

  def observe(self, io: TaskBuffers, only_reset: bool) -> None:
    wp.launch(cp_k.cartpole_observe_kernel, io.nworld, inputs=[int(only_reset), io.d.qpos, io.d.qvel, io.done, io.obs])

  def reset(self, io: TaskBuffers, mask: wp.array) -> None:
    wp.launch(
      cp_k.cartpole_reset_kernel,
      io.nworld,
      inputs=[io.seed, self.cfg.reset_noise, io.step_counter, mask, io.d.qpos, io.d.qvel],
    )

  def set_progress(self, io: TaskBuffers, progress: float) -> None:
    pass


CARTPOLE = TaskEntry(
  "cartpole",
  CartPoleTaskConfig,
  lambda c: CartPoleTask(c.cartpole),
  "Cart-pole driven right within a hard rail limit: a CPU-sized check that CaT learns from delta.",
)
