"""--run.init-actor (a new run from another run's actor) and --ppo.critic-warmup-iterations (CPU)."""

import pytest
import torch

from catwarp.checkpoints import CheckpointError
from catwarp.cli import main
from catwarp.config import CaTConfig, EnvConfig, PPOConfig, RunConfig
from catwarp.env import Env
from catwarp.evaluate import ACTOR_KEYS
from catwarp.runner import Runner, make_policy
from catwarp.runs import list_runs
from catwarp.tasks import make_task
from catwarp.warmstart import source_payload
from tests.helpers import WALKING_G1

SMALL = {"horizon": 6, "minibatch_size": 24, "epochs": 2, "actor_hidden": (16,), "critic_hidden": (16,)}


def cartpole_runner(tmp_path, name: str, seed: int, ppo: dict | None = None, **run) -> Runner:
  env = Env(make_task("cartpole"), EnvConfig(nworld=8, device="cpu", seed=seed), CaTConfig())
  cfg = RunConfig(console=False, log_dir=str(tmp_path), run_name=name, **run)
  return Runner(env, PPOConfig(**{**SMALL, **(ppo or {})}), cfg)


def split(policy) -> tuple[dict, dict]:
  """(actor entries, the other entries) of a policy's state dict, cloned."""
  sd = {k: v.detach().clone() for k, v in policy.state_dict().items()}
  actor = {k: v for k, v in sd.items() if k.startswith(ACTOR_KEYS)}
  return actor, {k: v for k, v in sd.items() if k not in actor}


def source_lr(folder) -> float:
  return float(torch.load(folder / "model.pt", weights_only=False)["lr"])


@pytest.fixture(scope="module")
def source(tmp_path_factory):
  """A cartpole run of 3 iterations (seed 5): its actor, normaliser and critic have all moved."""
  tmp = tmp_path_factory.mktemp("src")
  runner = cartpole_runner(tmp, "src", seed=5)
  runner.run_cfg.max_iterations = 3
  runner.learn()
  return runner.dir, split(runner.policy)


def test_init_actor_copies_the_actor_and_starts_the_rest_fresh(source, tmp_path):
  folder, (actor, rest) = source
  runner = cartpole_runner(tmp_path, "new", seed=1, init_actor=str(folder))
  got_actor, got_rest = split(runner.policy)
  assert set(got_actor) == set(actor) and any(k.startswith("obs_norm.") for k in actor)
  for k, v in actor.items():
    torch.testing.assert_close(got_actor[k], v, rtol=0, atol=0, msg=k)
  torch.manual_seed(1)  # the critic and its normaliser are a fresh network's, not the source's
  fresh = make_policy(runner.env, runner.ppo_cfg).state_dict()
  for k, v in got_rest.items():
    torch.testing.assert_close(v, fresh[k], rtol=0, atol=0, msg=k)
  assert any(not torch.equal(got_rest[k], rest[k]) for k in rest if k.startswith("critic."))
  assert runner.iteration == 0 and int(runner.env.c_max_initialized.numpy().sum()) == 0
  src_lr = source_lr(folder)
  assert runner.init_actor == {"source": str(folder), "task": "cartpole", "iteration": 3, "lr": src_lr}
  assert runner.payload()["init_actor"] == runner.init_actor
  # the adaptive lr starts at the source's (its 3 updates moved it off --ppo.lr), or at --ppo.lr
  assert src_lr != pytest.approx(PPOConfig().lr) and runner.ppo.lr == pytest.approx(src_lr)
  plain = cartpole_runner(tmp_path, "lr", seed=1, init_actor=str(folder), init_actor_lr=False)
  assert plain.ppo.lr == pytest.approx(PPOConfig().lr)
  fixed = cartpole_runner(tmp_path, "fx", seed=1, ppo={"lr_schedule": "fixed"}, init_actor=str(folder))
  assert fixed.ppo.lr == pytest.approx(PPOConfig().lr)  # a fixed schedule keeps the lr it is given


def test_critic_warmup_holds_the_actor_and_the_adaptive_lr(source, tmp_path):
  """2 warm-up iterations of 3: after each of the first two updates the actor (and log std) is the
  loaded one bit for bit and the lr is --ppo.lr (the critic learns at it), while the critic moves;
  the third update moves the actor, at the source's last lr."""
  folder, (actor, _) = source
  runner = cartpole_runner(tmp_path, "warm", seed=1, ppo={"critic_warmup_iterations": 2}, init_actor=str(folder))
  runner.run_cfg.max_iterations = 3
  after = []
  update = runner.ppo.update

  def recorded(*a, **k):
    lr = runner.ppo.lr  # the lr this update steps with
    out = update(*a, **k)
    after.append((split(runner.policy), lr, runner.ppo.actor_frozen))
    return out

  runner.ppo.update = recorded
  runner.learn()
  assert [frozen for *_, frozen in after] == [True, True, False]
  critic_before = None
  for i, ((got_actor, got_rest), lr, _) in enumerate(after[:2]):
    for k in actor:
      if k.startswith(("actor.", "log_std")):  # the normaliser's moments follow the rollouts
        torch.testing.assert_close(got_actor[k], actor[k], rtol=0, atol=0, msg=f"update {i + 1}: {k}")
    assert lr == pytest.approx(PPOConfig().lr), f"update {i + 1}: the adaptive lr moved while frozen"
    critic = got_rest["critic.0.weight"]
    assert critic_before is None or not torch.equal(critic, critic_before), "the critic did not learn"
    critic_before = critic
  (third_actor, _), third_lr, _ = after[2]
  assert not torch.equal(third_actor["actor.0.weight"], actor["actor.0.weight"]), "the actor stayed frozen"
  assert third_lr == pytest.approx(source_lr(folder)) != PPOConfig().lr  # the actor's first step: the source's lr
  # a resume of this run (its stored settings name the source still) keeps the run's own actor
  again = cartpole_runner(
    tmp_path, "warm", seed=1, ppo={"critic_warmup_iterations": 2}, init_actor=str(folder), resume=str(runner.dir)
  )
  assert torch.equal(again.policy.state_dict()["actor.0.weight"], third_actor["actor.0.weight"])
  assert again.iteration == 3 and again.init_actor == runner.init_actor and again._release_lr is None
  # resumed inside a (longer) warm-up, the switch to the source's lr is still to come
  longer = cartpole_runner(
    tmp_path, "warm", seed=1, ppo={"critic_warmup_iterations": 5}, init_actor=str(folder), resume=str(runner.dir)
  )
  assert longer._release_lr == pytest.approx(source_lr(folder))


def test_freezing_needs_the_warmup_option(tmp_path):
  runner = cartpole_runner(tmp_path, "x", seed=1)
  with pytest.raises(ValueError, match="--ppo.critic-warmup-iterations"):
    runner.ppo.freeze_actor(True)
  with pytest.raises(ValueError, match="--ppo.critic-warmup-iterations must be >= 0"):
    PPOConfig(critic_warmup_iterations=-1).validate()


def test_an_actor_of_another_task_fits_only_where_its_interface_does():
  task = make_task("g1-rough")  # the flat walker's observation blocks, joints and clock are g1-rough's
  assert source_payload(str(WALKING_G1), task, EnvConfig().decimation)["task"] == "g1-flat"
  with pytest.raises(CheckpointError, match=r"^--run.init-actor: a g1-flat actor does not fit solo12-flat \("):
    source_payload(str(WALKING_G1), make_task("solo12-flat"), EnvConfig().decimation)
  with pytest.raises(CheckpointError, match=r"^--run.init-actor: a g1-flat actor does not fit g1-rough \(control"):
    source_payload(str(WALKING_G1), task, 2 * EnvConfig().decimation)
  with pytest.raises(CheckpointError, match=r"^--run.init-actor: checkpoint .*nope.* does not exist"):
    source_payload("/nonexistent/nope", task, EnvConfig().decimation)


def test_a_misfit_network_size_names_the_option(source, tmp_path):
  folder, _ = source
  with pytest.raises(CheckpointError, match=r"another actor size: actor\.0\.weight .*--ppo.actor-hidden"):
    cartpole_runner(tmp_path, "y", seed=1, ppo={"actor_hidden": (8,)}, init_actor=str(folder))
  with pytest.raises(CheckpointError, match=r"differ in \['obs_norm.count', .*--ppo.normalize-obs"):
    cartpole_runner(tmp_path, "z", seed=1, ppo={"normalize_obs": False}, init_actor=str(folder))


def test_cli_refuses_bad_sources_in_one_line_before_building_the_env(source, tmp_path, capsys):
  folder, _ = source
  base = [
    "train",
    "g1-flat",
    "--env.nworld",
    "4",
    "--env.device",
    "cpu",
    "--run.no-console",
    "--run.log-dir",
    str(tmp_path),
  ]
  assert main([*base, "--run.init-actor", str(folder)]) == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and err[0].startswith("catwarp: error: --run.init-actor: a cartpole actor does not fit g1-flat")
  assert main(["train", "--run.resume", str(folder), "--run.init-actor", str(folder)]) == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert err[-1].startswith("catwarp: error: --run.init-actor starts a new run") and "--run.resume" in err[-1]


def test_g1_rough_starts_from_the_flat_walker(tmp_path):
  """`catwarp train g1-rough --run.init-actor WALKER --ppo.critic-warmup-iterations 2`: after its 2
  iterations the actor is the walker's (normaliser apart), the critic is g1-rough's own size (the
  privileged inputs), and the checkpoint says where the actor came from."""
  code = main(
    ["train", "g1-rough", "--env.nworld", "4", "--env.device", "cpu", "--ppo.horizon", "4", "--ppo.minibatch-size",
     "8", "--ppo.epochs", "1", "--run.no-console", "--run.max-iterations", "2", "--run.log-dir", str(tmp_path),
     "--run.run-name", "r", "--run.init-actor", str(WALKING_G1), "--ppo.critic-warmup-iterations", "2"]
  )  # fmt: skip
  assert code == 0
  got = torch.load(tmp_path / "r" / "model.pt", weights_only=False)
  walker = torch.load(WALKING_G1, map_location="cpu", weights_only=False)
  for k, v in walker["policy"].items():
    if k.startswith(("actor.", "log_std")):
      torch.testing.assert_close(got["policy"][k], v, rtol=0, atol=0, msg=k)
  assert got["num_critic_obs"] > walker["num_critic_obs"] and got["iteration"] == 2
  want = {"source": str(WALKING_G1), "task": "g1-flat", "iteration": walker["iteration"], "lr": float(walker["lr"])}
  assert got["init_actor"] == want and got["lr"] == pytest.approx(PPOConfig().lr)  # the warm-up's, held
  (row,) = list_runs(tmp_path)  # catwarp runs says where the actor came from
  assert row["init_actor"] == got["init_actor"]
