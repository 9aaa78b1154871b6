"""Domain randomisation on Warp's CPU device: worlds really differ, and the captured step reads the
parameters written after its capture (also on CUDA, where the capture is a CUDA graph: the GPU
machine's tests phase runs this file)."""

import dataclasses

import numpy as np
import pytest
import torch
import warp as wp

from catwarp.config import EnvConfig
from catwarp.env import Env
from catwarp.randomize import RandomizeConfig
from catwarp.tasks import make_task
from catwarp.tasks.rough import PushConfig
from catwarp.terrain import TerrainConfig

CUDA = pytest.param(
  "cuda:0",
  marks=pytest.mark.skipif(not (torch.cuda.is_available() and wp.is_cuda_available()), reason="needs a CUDA device"),
)
TERRAIN = TerrainConfig(kinds=("flat",), levels=1, tile_size=4.0, resolution=0.2, platform=1.0)


def total_mass_from_gravity(env: Env) -> np.ndarray:
  """(N,) total mass seen by the physics: the free joint's vertical bias force over g (robots at
  rest just after a reset, so the velocity terms are negligible)."""
  return env.d.qfrc_bias.numpy()[:, 2] / -env.mjm.opt.gravity[2]


@pytest.mark.parametrize("device", ["cpu", CUDA])
def test_worlds_differ_and_the_captured_step_reads_new_parameters(device):
  cfg = RandomizeConfig(base_mass_add=(0.0, 10.0))
  task = make_task("g1-rough", terrain=TERRAIN, pushes=PushConfig(mode="off"), randomize=cfg)
  n = 4
  env = Env(task, EnvConfig(nworld=n, device=device, seed=5))
  assert env.graph is not None  # every step below replays the graph captured at construction
  mjm, m, p = env.mjm, env.m, task.parameters
  base = mjm.body("pelvis").id
  mass = m.body_mass.numpy().copy()  # numpy() of a CPU array is a view (of a CUDA one, a copy)
  assert mass.shape == (n, mjm.nbody)
  np.testing.assert_allclose(mass[:, base] - mjm.body_mass[base], p["base_mass_add"], atol=1e-5)
  assert np.ptp(mass.sum(1)) > 1.0  # the worlds' robots weigh differently
  np.testing.assert_allclose(m.body_ipos.numpy()[:, base] - mjm.body_ipos[base], p["base_com"], atol=1e-6)
  np.testing.assert_allclose(
    m.geom_friction.numpy()[:, :, 0], np.repeat(p["friction"][:, None], mjm.ngeom, 1), rtol=1e-6
  )
  kp = p["motor_strength"] * p["kp_scale"]
  np.testing.assert_allclose(
    m.actuator_gainprm.numpy()[:, :, 0], kp[:, None] * mjm.actuator_gainprm[None, :, 0], rtol=1e-5
  )
  np.testing.assert_allclose(
    m.actuator_biasprm.numpy()[:, :, 1], kp[:, None] * mjm.actuator_biasprm[None, :, 1], rtol=1e-5
  )
  kd = p["motor_strength"] * p["kd_scale"]
  np.testing.assert_allclose(
    m.actuator_biasprm.numpy()[:, :, 2], kd[:, None] * mjm.actuator_biasprm[None, :, 2], rtol=1e-5
  )
  np.testing.assert_allclose(m.body_subtreemass.numpy()[:, 0], mass.sum(1), rtol=1e-5)  # set_const, per world
  assert np.ptp(m.dof_invweight0.numpy()[:, 2]) > 0  # the base's vertical inverse weight follows its mass

  zeros = torch.zeros((n, task.num_actions), device=env.torch_device)
  env.reset()
  env.step(zeros)
  np.testing.assert_allclose(total_mass_from_gravity(env), mass.sum(1), rtol=0.02)

  task.randomization = dataclasses.replace(cfg, base_mass_add=(20.0, 30.0))
  new = task.rerandomize(env.io, seed=11)
  heavier = env.m.body_mass.numpy().sum(1)
  assert np.all(heavier > mass.sum(1) + 9.0) and not np.allclose(new["friction"], p["friction"])
  env.reset()
  env.step(zeros)  # the same graph, the new masses
  np.testing.assert_allclose(total_mass_from_gravity(env), heavier, rtol=0.02)


def test_randomization_off_keeps_the_model_and_ranges_are_checked():
  task = make_task("g1-rough", terrain=TERRAIN, randomize=RandomizeConfig(enabled=False))
  env = Env(task, EnvConfig(nworld=2, device="cpu", seed=0, graph=False))
  np.testing.assert_allclose(env.m.body_mass.numpy(), np.tile(env.mjm.body_mass, (2, 1)), rtol=1e-6)
  assert task.parameters == {}
  with pytest.raises(ValueError, match=r"--randomize.friction must be \(lo, hi\) with lo <= hi"):
    RandomizeConfig(friction=(1.0, 0.5)).validate()
  with pytest.raises(ValueError, match="--randomize.kp-scale must be > 0"):
    RandomizeConfig(kp_scale=(0.0, 1.0)).validate()
  # a mass taken off the base beyond what it has: refused with the modelled mass, before any step
  heavy = RandomizeConfig(base_mass_add=(-100.0, 0.0))
  with pytest.raises(ValueError, match=r"--randomize.base-mass-add must keep the base's mass above 0 \(it is "):
    Env(make_task("g1-rough", terrain=TERRAIN, randomize=heavy), EnvConfig(nworld=2, device="cpu", seed=0, graph=False))
