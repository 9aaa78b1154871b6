"""The G1 env on Warp's CPU device: graph replay, observation layout, resets, contact usage."""

import numpy as np
import pytest
import torch
import warp as wp

from catwarp.config import EnvConfig
from catwarp.env import Env
from catwarp.kernels.mdp import Stat
from catwarp.tasks import make_task


def make_env(graph: bool, nworld: int = 4) -> Env:
  return Env(make_task("g1-flat"), EnvConfig(nworld=nworld, device="cpu", graph=graph, seed=3))


def actions_at(t: int, n: int) -> torch.Tensor:
  g = torch.Generator().manual_seed(t)
  return 0.5 * torch.randn(n, 12, generator=g)


def test_graph_replay_equals_eager_stepping():
  eager, graph = make_env(False), make_env(True)
  assert graph.graph is not None and eager.graph is None
  for t in range(30):
    a = actions_at(t, 4)
    eager.step(a)
    graph.step(a)
  for name in ("obs", "reward", "delta", "c", "done", "c_max"):
    torch.testing.assert_close(graph.view(name), eager.view(name), rtol=0, atol=0, msg=name)
  np.testing.assert_array_equal(graph.d.qpos.numpy(), eager.d.qpos.numpy())


def test_observations_have_the_documented_layout_and_are_finite():
  env = make_env(True)
  task = env.task
  lay = task.obs_layout
  obs = env.view("obs")
  assert obs.shape == (4, task.num_obs) == (4, 49)
  # freshly reset: standing pose, zero previous action, upright base
  q0 = torch.tensor(env.mjm.key_qpos[0][7:19])
  assert torch.all((obs[:, lay["q"]]).abs() <= task.cfg.joint_noise + 1e-6)
  assert torch.all(obs[:, lay["last_action"]] == 0)
  torch.testing.assert_close(obs[:, lay["gravity"]], torch.tensor([[0.0, 0.0, -1.0]] * 4), atol=1e-5, rtol=0)
  phase = obs[:, lay["phase"]]
  torch.testing.assert_close(phase[:, 0] ** 2 + phase[:, 1] ** 2, torch.ones(4))
  torch.testing.assert_close(phase[:, :2], -phase[:, 2:])  # legs half a period apart
  lo, hi = torch.tensor(task.cfg.command_lo), torch.tensor(task.cfg.command_hi)
  assert torch.all(obs[:, lay["command"]] >= lo - 1e-6) and torch.all(obs[:, lay["command"]] <= hi + 1e-6)
  for t in range(60):
    env.step(actions_at(t, 4))
    assert torch.isfinite(obs).all()
    assert torch.all(obs[:, lay["last_action"]][env.view("done") == 0] == actions_at(t, 4)[env.view("done") == 0])
  assert q0.shape == (12,)


def test_falls_reset_worlds_and_stats_count_them():
  env = make_env(True)
  stats_before = env.pop_stats()[0]
  assert stats_before[Stat.STEPS] == 0
  for _ in range(150):  # unactuated-ish G1 falls within 3 s
    env.step(torch.full((4, 12), 2.0))
  stats, violated = env.pop_stats()
  assert stats[Stat.STEPS] == 600
  assert stats[Stat.FALLS] >= 1
  assert stats[Stat.OVERFLOW_WORLDS] == 0 and stats[Stat.NAN_WORLDS] == 0
  assert violated.shape == (env.task.layout.size,)
  # after a reset the base is back at the keyframe height
  assert np.all(env.d.qpos.numpy()[:, 2] > 0.3)
  used, size = env.contact_usage()
  assert 0 <= used <= size


def test_bad_env_config_is_rejected():
  with pytest.raises(ValueError, match="env.nworld"):
    EnvConfig(nworld=0).validate()


def test_non_finite_state_is_detected_and_reset():
  env = make_env(True)
  env.pop_stats()
  qpos = env.d.qpos.numpy()
  qpos[2, 7] = np.nan
  env.d.qpos.assign(qpos)
  env.step(torch.zeros(4, 12))
  stats, _ = env.pop_stats()
  assert stats[Stat.NAN_WORLDS] >= 1
  assert env.view("done")[2] == 1 and env.view("timeout")[2] == 0
  assert np.all(np.isfinite(env.d.qpos.numpy())) and torch.isfinite(env.view("obs")).all()


def test_undriven_actuators_hold_the_keyframe_targets():
  env = make_env(True)
  env.step(actions_at(0, 4))
  driven = env.task.actuator_ids(env.mjm)
  undriven = np.setdiff1d(np.arange(env.mjm.nu), driven)
  assert len(undriven) == 17  # waist and arms
  ctrl = env.d.ctrl.numpy()
  np.testing.assert_allclose(ctrl[:, undriven], np.broadcast_to(env.mjm.key_ctrl[0][undriven], (4, 17)), atol=1e-6)
  elbow = env.mjm.actuator("left_elbow").id
  assert ctrl[0, elbow] == pytest.approx(0.9)  # the keyframe's elbow, not 0 rad
  a = np.clip(actions_at(0, 4).numpy(), -5, 5)
  np.testing.assert_allclose(ctrl[:, driven], env.mjm.key_ctrl[0][driven] + 0.25 * a, atol=1e-6)


def test_only_the_floor_is_ground_for_the_feet():
  env = make_env(False, nworld=1)
  ground = env.task.geom_ground.numpy()
  assert ground.sum() == 1 and env.mjm.geom(int(np.argmax(ground))).name == "floor"


def test_fresh_worlds_see_no_clearance_violation_from_their_spawn_height():
  # About a third of fresh worlds landed a foot that joint noise had lifted, and that landing was
  # counted as the end of a swing whose apex was the spawn height.
  env = make_env(True, nworld=16)
  env.set_progress(1.0)  # final h_apex_min; the clearance term is computed whatever its p_max
  clearance = env.task.layout.slices()["clearance"]
  for _ in range(5):
    env.step(torch.zeros(16, 12))
    assert torch.all(env.view("c")[:, clearance] <= 0), env.view("c")[:, clearance]


def test_terminal_observation_carries_the_last_action():
  env = Env(
    make_task("g1-flat"), EnvConfig(nworld=4, device="cpu", seed=3, episode_length_s=0.1, stagger_episodes=False)
  )
  lay = env.task.obs_layout["last_action"]
  seen = 0
  for t in range(12):
    a = actions_at(t, 4) * 4  # some beyond the clip of 5
    env.step(a)
    ended = env.view("timeout").bool()
    if ended.any():
      seen += int(ended.sum())
      torch.testing.assert_close(env.view("terminal_obs")[ended][:, lay], a.clamp(-5, 5)[ended])
      assert torch.all(env.view("obs")[ended][:, lay] == 0)  # the new episode starts from a zero action
  assert seen >= 4


def test_solver_limits_are_counted_not_printed(capfd):
  import ctypes

  import mujoco_warp as mjw

  libc = ctypes.CDLL(None)
  env = make_env(False, nworld=4)
  env.m.opt.iterations = 1  # one solver iteration cannot converge: every world hits the limit
  env.m.opt.ls_iterations = 1
  for t in range(3):
    env.step(actions_at(t, 4))
  libc.fflush(None)  # Warp's CPU kernels print through C's stdio
  stats, _ = env.pop_stats()
  assert stats[Stat.SOLVER_LIMIT] == stats[Stat.STEPS] == 12 and stats[Stat.OVERFLOW_WORLDS] == 0
  assert "limit reached" not in capfd.readouterr().out
  env.m.opt.warn_overflow = int(mjw.OverflowType.ALL)  # MuJoCo-Warp's own prints, which the env turns off
  env.step(actions_at(3, 4))
  libc.fflush(None)
  assert "iterations limit reached" in capfd.readouterr().out


def test_a_restored_state_steps_on_exactly_as_the_original():
  def short_episodes():  # time-outs every 5 steps: the continuation resets worlds (the reset's random draws)
    return Env(
      make_task("g1-flat"), EnvConfig(nworld=4, device="cpu", seed=3, episode_length_s=0.1, stagger_episodes=False)
    )

  a, b = short_episodes(), short_episodes()
  for t in range(3):
    a.step(actions_at(t, 4))
  state = a.state_dict()
  assert state["data.qpos"].shape == (4, a.mjm.nq) and "env.step_counter" in state and "task.command" in state
  # the buffers inside the task's kernel structs are state too: the feet's swing memory, the apex minimum
  assert {"task.feet.contact_prev", "task.feet.last_apex", "task.limits.h_apex_min"} <= set(state)
  resets = 0
  for t in range(3, 8):
    a.step(actions_at(t, 4))
    resets += int(a.view("done").sum())
  assert resets >= 4
  expect = {k: a.view(k).clone() for k in ("obs", "reward", "c", "done")}
  expect["qpos"] = wp.to_torch(a.d.qpos).clone()
  assert b.load_state_dict(state) is None  # into b's own arrays: its captured graph replays on them
  np.testing.assert_array_equal(b.task.feet.contact_prev.numpy(), state["task.feet.contact_prev"])
  for t in range(3, 8):
    b.step(actions_at(t, 4))
  torch.testing.assert_close(wp.to_torch(b.d.qpos), expect.pop("qpos"), rtol=0, atol=0)
  for k, v in expect.items():
    torch.testing.assert_close(b.view(k), v, rtol=0, atol=0)
  other = Env(make_task("g1-flat"), EnvConfig(nworld=2, device="cpu", seed=3))
  assert "has shape (4," in other.load_state_dict(state)  # another world count: refused, nothing written


LOADED_MODULES = """
import sys, torch, warp as wp
from warp._src.context import user_modules
from catwarp.config import EnvConfig
from catwarp.env import Env
from catwarp.tasks import make_task
if sys.argv[1]:
  wp.config.kernel_cache_dir = sys.argv[1]
env = Env(make_task("g1-flat"), EnvConfig(nworld=2, device="cpu", seed=0, compile_workers=int(sys.argv[2])))
env.step(torch.zeros(2, 12))
static = ("mujoco_warp._src.", "catwarp.kernels.")
print(" ".join(sorted(n for n, m in user_modules.items() if n.startswith(static) and m.execs)))
"""


@pytest.mark.slow
def test_the_g1_tasks_warp_modules_are_those_a_step_loads_and_preload_in_parallel(tmp_path):
  import subprocess
  import sys

  def run(workers: int, cache: str) -> tuple[set[str], str]:  # a fresh process
    env = {**__import__("os").environ, "CATWARP_VERBOSE": "1"}
    proc = subprocess.run(
      [sys.executable, "-c", LOADED_MODULES, cache, str(workers)], capture_output=True, text=True, env=env
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return set(proc.stdout.split("\n")[-2].split()), proc.stdout + proc.stderr

  loaded, _ = run(0, "")  # no preload (the usual kernel cache): what one step loads by itself
  assert loaded == set(make_task("g1-flat").warp_modules)  # no stale and no missing entry
  loaded, log = run(2, str(tmp_path / "cold"))  # a cold cache, the static modules compiled on two threads first
  assert loaded == set(make_task("g1-flat").warp_modules)
  compiled = [ln.split()[1] for ln in log.splitlines() if ln.startswith("Module ") and "(compiled)" in ln]
  assert len(compiled) == len(set(compiled)) and set(make_task("g1-flat").warp_modules) <= set(compiled)  # each once
