"""Provenance: the source tree's commit and state, the records a run keeps per training process (in
the checkpoint and run.json, carried over a resume), and what an evaluation's JSON says of both."""

import json
import subprocess

import pytest
import torch

from catwarp import provenance
from catwarp.cli import main

CARTPOLE = ["train", "cartpole", "--env.device", "cpu", "--env.nworld", "4", "--ppo.horizon", "4",
            "--ppo.minibatch-size", "8", "--ppo.epochs", "1", "--run.no-console"]  # fmt: skip


def _git(root, *args):
  subprocess.run(["git", "-C", str(root), *args], check=True, capture_output=True)


def test_the_source_tree_is_its_commit_and_whether_tracked_files_changed(tmp_path, monkeypatch):
  assert provenance.source_tree(tmp_path) is None  # not a checkout (an installed wheel)
  commit = "0123456789abcdef0123456789abcdef01234567"
  for given, want in [(commit, False), (commit + "+dirty", True)]:  # a copy that says where it came from
    monkeypatch.setenv(provenance.SOURCE_ENV, given)
    assert provenance.source_tree(tmp_path) == {"commit": commit, "dirty": want}
  for bad in ("", "abc", commit + "+other", commit.upper()):
    monkeypatch.setenv(provenance.SOURCE_ENV, bad)
    assert provenance.source_tree(tmp_path) is None
  monkeypatch.setenv(provenance.SOURCE_ENV, commit)  # a checkout's own git wins over the variable
  _git(tmp_path, "init", "-q")
  assert provenance.source_tree(tmp_path) is None  # a checkout without a commit: git cannot tell
  (tmp_path / "a.py").write_text("x = 1\n")
  _git(tmp_path, "add", "a.py")
  _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "one")
  head = subprocess.run(["git", "-C", str(tmp_path), "rev-parse", "HEAD"], capture_output=True, text=True).stdout
  assert provenance.source_tree(tmp_path) == {"commit": head.strip(), "dirty": False}
  (tmp_path / "b.py").write_text("untracked files do not count\n")
  assert provenance.source_tree(tmp_path)["dirty"] is False
  (tmp_path / "a.py").write_text("x = 2\n")
  assert provenance.source_tree(tmp_path) == {"commit": head.strip(), "dirty": True}


def test_describe_names_each_process_its_device_and_commit():
  records = [
    {"from_iteration": 0, "to_iteration": 5, "device": "NVIDIA H100", "ranks": 1,
     "source": {"commit": "0123456789abcdef", "dirty": False}},
    {"from_iteration": 5, "to_iteration": 9, "device": "cpu", "ranks": 2, "source": None},
  ]  # fmt: skip
  assert provenance.describe(records) == "it. 0-5 on NVIDIA H100 x1, 0123456789; it. 5-9 on cpu x2, no checkout"
  records[0]["source"]["dirty"] = True
  assert "0123456789 (modified)" in provenance.describe(records)
  assert provenance.describe(None).startswith("no provenance")


@pytest.mark.slow
def test_a_run_records_each_training_process_and_its_evaluation_says_so(tmp_path, capsys):
  run = tmp_path / "r"
  assert main(CARTPOLE + ["--run.max-iterations", "2", "--run.log-dir", str(tmp_path), "--run.run-name", "r"]) == 0
  assert main(["train", "--run.resume", str(run), "--run.max-iterations", "3"]) == 0
  records = json.loads((run / "run.json").read_text())
  assert records["task"] == "cartpole"
  first, second = records["provenance"]
  assert (first["from_iteration"], first["to_iteration"]) == (0, 2)
  assert (second["from_iteration"], second["to_iteration"]) == (2, 3)
  assert first["argv"][:3] == ["catwarp", "train", "cartpole"] and second["argv"][:2] == ["catwarp", "train"]
  for r in (first, second):
    assert r["device"] == "cpu" and r["nworld"] == 4 and r["ranks"] == 1
    assert r["versions"]["catwarp"] == __import__("catwarp").__version__
    assert r["versions"]["warp"] == __import__("warp").__version__
    assert r["source"] == provenance.source_tree()  # this checkout's commit (None from a wheel)
  assert torch.load(run / "model.pt", weights_only=False)["provenance"] == records["provenance"]
  from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

  events = EventAccumulator(str(run), size_guidance={"tensors": 0})
  events.Reload()  # each process wrote its settings and its record as text, at its first iteration
  texts = {tag: [(e.step, e.tensor_proto.string_val[0].decode()) for e in events.Tensors(tag)]
           for tag in events.Tags()["tensors"] if tag.startswith("run/")}  # fmt: skip
  assert sorted(texts) == ["run/config/text_summary", "run/provenance/text_summary"]
  assert [step for step, _ in texts["run/provenance/text_summary"]] == [0, 2]
  shown = texts["run/provenance/text_summary"][1][1]
  assert json.loads(shown.strip("`\n"))["from_iteration"] == 2
  assert '"task": "cartpole"' in texts["run/config/text_summary"][0][1]

  capsys.readouterr()
  out = tmp_path / "eval.json"
  args = ["eval", "--checkpoint", str(run), "--trials", "2", "--duration-s", "0.2", "--device", "cpu"]
  assert main(args + ["--output", str(out)]) == 0
  result = json.loads(out.read_text())
  assert result["trained"] == records["provenance"] and result["measured"]["device"] == "cpu"
  assert set(result["measured"]["versions"]) == {"warp", "mujoco", "mujoco_warp", "torch"}
  assert "policy: it. 0-2 on cpu x1" in capsys.readouterr().err

  # an older checkpoint without records still evaluates, and says it has none
  payload = torch.load(run / "model.pt", weights_only=False)
  del payload["provenance"]
  torch.save(payload, tmp_path / "old.pt")
  out = tmp_path / "old.json"
  assert main(["eval", "--checkpoint", str(tmp_path / "old.pt"), *args[3:], "--output", str(out)]) == 0
  assert json.loads(out.read_text())["trained"] is None
  # a run that overwrites the folder starts its own records
  assert main(CARTPOLE + ["--run.max-iterations", "1", "--run.log-dir", str(tmp_path), "--run.run-name", "r",
                          "--run.overwrite"]) == 0  # fmt: skip
  (only,) = json.loads((run / "run.json").read_text())["provenance"]
  assert (only["from_iteration"], only["to_iteration"]) == (0, 1)


@pytest.mark.slow
def test_runs_lists_each_run_its_records_and_its_evaluations(tmp_path, capsys):
  from catwarp.runs import list_runs

  for name, iterations in (("a", 2), ("b", 1)):
    args = CARTPOLE + ["--run.max-iterations", str(iterations), "--run.log-dir", str(tmp_path), "--run.run-name", name]
    assert main(args) == 0
  evaluate = ["eval", "--checkpoint", str(tmp_path / "a"), "--trials", "2", "--duration-s", "0.2", "--device", "cpu"]
  assert main(evaluate + ["--output", str(tmp_path / "eval" / "a" / "eval.json")]) == 0
  suite = {"passed": {"v_xy_error": True, "yaw_rate_error": False, "push_0.6": False, "walks": False}}
  (tmp_path / "eval" / "a" / "suite.json").write_text(json.dumps(suite))
  (tmp_path / "eval" / "a" / "broken.json").write_text("{")
  box = {"success_rate": 0.0, "falls": 0.0, "box_drops": 0.0625, "held_at_end": 0.9375}
  (tmp_path / "eval" / "a" / "box.json").write_text(json.dumps(box))
  (tmp_path / "c").mkdir()  # a run whose checkpoint is damaged, and a folder that is no run
  (tmp_path / "c" / "model.pt").write_bytes(b"not a checkpoint")
  (tmp_path / "notes").mkdir()
  capsys.readouterr()

  assert main(["runs", "--log-dir", str(tmp_path)]) == 0
  out = capsys.readouterr().out
  rows = {line.split()[0]: line for line in out.splitlines() if not line.startswith(" ")}
  assert set(rows) == {"a", "b", "c"}  # eval/ and notes/ hold no run
  assert "cartpole" in rows["a"] and "it.      2" in rows["a"] and "it.      1" in rows["b"]
  assert "model.pt cannot be read" in rows["c"]
  assert "trained: it. 0-2 on cpu x1" in out and "eval.json: falls" in out
  assert "suite.json: does not walk (yaw_rate_error, push_0.6 not met)" in out and "broken.json: unreadable" in out
  assert "box.json: success 0.0 %, falls 0.0 %, drops 6.2 %, never let go 93.8 %" in out

  assert main(["runs", "--log-dir", str(tmp_path), "--json"]) == 0
  listed = {r["run"]: r for r in json.loads(capsys.readouterr().out)}
  assert listed["a"]["iteration"] == 2 and listed["a"]["task"] == "cartpole"
  assert listed["a"]["provenance"] == json.loads((tmp_path / "a" / "run.json").read_text())["provenance"]
  assert listed["b"]["evaluations"] == {} and "error" in listed["c"]
  assert [r["run"] for r in list_runs(tmp_path)][-1] == "c"  # oldest first: c was written last

  assert main(["runs", "--log-dir", str(tmp_path / "none")]) == 2
  assert capsys.readouterr().err.strip() == f"catwarp: error: --log-dir {tmp_path / 'none'} is not a folder"


def test_runs_shows_a_terrain_runs_mean_level():
  from catwarp.runs import format_runs

  row = {"run": "r", "task": "g1-rough", "iteration": 689, "elapsed_s": 200.0, "env_steps_per_s": 338e3,
         "track_lin": 0.547, "terrain_level": 4.873, "provenance": None, "evaluations": {}}  # fmt: skip
  head = format_runs([row]).splitlines()[0]
  assert head.endswith("338.0k steps/s  track 0.547  level 4.87")
  flat = {k: v for k, v in row.items() if k != "terrain_level"}
  assert "level" not in format_runs([flat])
  assert "actor from" not in format_runs([row])
  tuned = {**row, "init_actor": {"source": "runs/g1-flat-a", "task": "g1-flat", "iteration": 1411}}
  lines = [line.strip() for line in format_runs([tuned]).splitlines()]
  assert lines[2] == "actor from: runs/g1-flat-a (a g1-flat run at iteration 1411)"


def test_a_run_file_that_cannot_be_written_is_one_warning_and_training_goes_on(tmp_path, monkeypatch, capsys):
  import catwarp.runner

  def full_disk(path, payload):
    raise OSError(28, "No space left on device")

  monkeypatch.setattr(catwarp.runner, "write_json", full_disk)
  args = CARTPOLE + ["--run.max-iterations", "2", "--run.log-dir", str(tmp_path), "--run.run-name", "r"]
  assert main(args) == 0
  warnings = [line for line in capsys.readouterr().err.splitlines() if "run.json" in line]
  assert warnings and all(
    line == f"catwarp: warning: could not write {tmp_path / 'r' / 'run.json'} (No space left on device)"
    for line in warnings
  )
  payload = torch.load(tmp_path / "r" / "model.pt", weights_only=False)  # the checkpoint keeps the records
  assert payload["iteration"] == 2 and payload["provenance"][0]["to_iteration"] == 2
  assert not (tmp_path / "r" / "run.json").exists()


@pytest.mark.slow
def test_runs_groups_the_seeds_of_one_experiment(tmp_path, capsys):
  from catwarp.runs import settings_key

  for name, extra in (("a", ["--env.seed", "0"]), ("b", ["--env.seed", "1", "--run.save-interval", "7"]),
                      ("c", ["--env.seed", "0", "--ppo.lr", "1e-3"])):  # fmt: skip
    assert (
      main(CARTPOLE + ["--run.max-iterations", "1", "--run.log-dir", str(tmp_path), "--run.run-name", name, *extra])
      == 0
    )
  for name, walks in (("a", True), ("b", False)):
    (tmp_path / "eval" / name).mkdir(parents=True)
    passed = {"v_xy_error": walks, "walks": walks}
    (tmp_path / "eval" / name / "suite.json").write_text(json.dumps({"passed": passed}))
  configs = {n: torch.load(tmp_path / n / "model.pt", weights_only=False)["config"] for n in "abc"}
  assert settings_key(configs["a"]) == settings_key(configs["b"]) != settings_key(configs["c"])
  assert configs["a"]["env"]["seed"] == 0  # the key leaves the config itself as it was
  capsys.readouterr()

  assert main(["runs", "--log-dir", str(tmp_path), "--seeds", "--json"]) == 0
  first, second = json.loads(capsys.readouterr().out)
  assert first["runs"] == ["a", "b"] and first["seeds"] == [0, 1] and first["iterations"] == [1, 1]
  assert first["suites"] == {"suite.json": {"walk": 1, "of": 2}} and first["figure"] == "reward"
  rewards = [torch.load(tmp_path / n / "model.pt", weights_only=False)["history"][-1]["reward"] for n in "ab"]
  assert first["spread"]["mean"] == pytest.approx(sum(rewards) / 2)
  assert first["spread"]["min"] == pytest.approx(min(rewards)) and first["spread"]["max"] == pytest.approx(max(rewards))
  assert second["runs"] == ["c"] and second["suites"] == {} and second["spread"]["std"] == 0.0

  assert main(["runs", "--log-dir", str(tmp_path), "--seeds"]) == 0
  out = capsys.readouterr().out
  assert f"settings {first['settings']}  cartpole     2 run(s), seeds 0, 1  reward" in out
  assert "  suite.json: 1 of 2 walk" in out and "  runs: a, b" in out
