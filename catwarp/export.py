"""`catwarp export --checkpoint RUN`: the actor as ONNX, its observation normaliser folded in, and a
JSON sidecar with everything a deployment needs, read from the task's own layout and model.

The ONNX graph is written node by node (onnx.helper), not traced: input `obs` (B, num_obs) float32,
output `actions` (B, num_actions), the policy's mean action before clipping:
  x = clip((obs - mean) / sqrt(var + eps), -c, c);  h = ELU(x W1^T + b1) ...;  actions = h Wn^T + bn

The sidecar (SIDECAR_FORMAT) holds: the observation blocks (name, offset, size, scale; the ONNX
input is the raw concatenation, the scales are 1 today), the joints in the policy's action order and
in the robot package's, the default pose q_0, the action scale alpha (PD target q_0 + alpha *
clip(a, +-clip), Eq. 4) and clip, every actuator's PD gains and effort limit, the physics timestep,
the decimation and the control period, the gait clock (period, per-foot phase offsets), the command
ranges, the task with its stored config, and the catwarp, MuJoCo, robot package (example-robot-data) and
checkpoint identities.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import pathlib

import numpy as np

SIDECAR_FORMAT = 1


def _sha256(path: pathlib.Path) -> str:
  return hashlib.sha256(path.read_bytes()).hexdigest()


def actor_onnx(policy, opset: int = 17, mirror=None):
  """The ONNX model of `policy.mu` (an ActorCritic in eval mode). With `mirror` (a TorchMirror), of
  its mirror-symmetrised actor instead (symmetry.Symmetrised): the same weights applied to obs and
  to M_s obs, and (mu + M_a mu_m) / 2 out."""
  import onnx
  from onnx import TensorProto, helper, numpy_helper
  from torch import nn

  from catwarp.modules import RunningNorm

  nobs, na = policy.num_obs, policy.num_actions
  inits, nodes = [], []

  def const(name, value, dtype=np.float32):
    inits.append(numpy_helper.from_array(np.asarray(value, dtype), name))
    return name

  acts = [m for m in policy.actor if not isinstance(m, nn.Linear)]
  if not all(isinstance(m, nn.ELU) and m.alpha == 1.0 for m in acts):
    raise ValueError(f"export knows Linear and ELU(1) layers, the actor has {sorted({type(m).__name__ for m in acts})}")
  norm = policy.obs_norm
  if isinstance(norm, RunningNorm):
    const("obs_mean", norm.mean.detach().cpu().numpy())
    const("obs_std", np.sqrt(norm.var.detach().cpu().numpy() + norm.eps))
    const("clip_lo", -norm.clip)
    const("clip_hi", norm.clip)
  linears = [m for m in policy.actor if isinstance(m, nn.Linear)]
  for i, layer in enumerate(linears):
    const(f"W{i}", layer.weight.detach().cpu().numpy())
    const(f"b{i}", layer.bias.detach().cpu().numpy())

  def actor(x: str, out: str, p: str = "") -> None:
    """The normaliser and the MLP from input `x` to output `out`, its node outputs prefixed by p."""
    if isinstance(norm, RunningNorm):
      nodes.append(helper.make_node("Sub", [x, "obs_mean"], [f"{p}centred"]))
      nodes.append(helper.make_node("Div", [f"{p}centred", "obs_std"], [f"{p}scaled"]))
      nodes.append(helper.make_node("Clip", [f"{p}scaled", "clip_lo", "clip_hi"], [f"{p}x0"]))
      x = f"{p}x0"
    for i in range(len(linears)):
      z = out if i == len(linears) - 1 else f"{p}z{i}"
      nodes.append(helper.make_node("Gemm", [x, f"W{i}", f"b{i}"], [z], transB=1))
      if i < len(linears) - 1:
        nodes.append(helper.make_node("Elu", [z], [f"{p}h{i}"], alpha=1.0))
        x = f"{p}h{i}"

  if mirror is None:
    actor("obs", "actions")
  else:  # M_s obs = obs[:, perm] * sign, then the same for the actions with M_a
    perm = lambda t: t.detach().cpu().numpy().astype(np.int64)  # noqa: E731
    sign = lambda t: t.detach().cpu().numpy()  # noqa: E731
    nodes.append(
      helper.make_node("Gather", ["obs", const("obs_perm", perm(mirror.obs_perm), np.int64)], ["obs_p"], axis=1)
    )
    nodes.append(helper.make_node("Mul", ["obs_p", const("obs_sign", sign(mirror.obs_sign))], ["obs_m"]))
    actor("obs", "mu")
    actor("obs_m", "mu_of_m", "m_")
    nodes.append(
      helper.make_node("Gather", ["mu_of_m", const("act_perm", perm(mirror.act_perm), np.int64)], ["mu_p"], axis=1)
    )
    nodes.append(helper.make_node("Mul", ["mu_p", const("act_sign", sign(mirror.act_sign))], ["mu_m"]))
    nodes.append(helper.make_node("Add", ["mu", "mu_m"], ["mu_sum"]))
    nodes.append(helper.make_node("Mul", ["mu_sum", const("half", 0.5)], ["actions"]))
  graph = helper.make_graph(
    nodes, "catwarp_actor" if mirror is None else "catwarp_actor_symmetrised",
    [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", nobs])],
    [helper.make_tensor_value_info("actions", TensorProto.FLOAT, ["batch", na])],
    initializer=inits,
  )  # fmt: skip
  model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)], producer_name="catwarp")
  model.ir_version = 8  # readable by onnxruntime releases of the last years
  onnx.checker.check_model(model)
  return model


def sidecar(env, payload: dict, checkpoint: str, task_config: dict | None = None) -> dict:
  """The deployment facts of `env`'s task (built from the checkpoint `payload`; with `task_config`,
  {section: dict}, another task's, whose default options the env was built with)."""
  import mujoco

  import catwarp
  from catwarp.capabilities import Commanded
  from catwarp.provenance import package_version

  task, mjm = env.task, env.mjm
  description = getattr(task, "description", None)
  joints = list(getattr(task, "joints", ()))
  qadr = {mjm.joint(j).name: int(mjm.jnt_qposadr[mjm.joint(j).id]) for j in joints}
  key = mjm.key_qpos[0]
  actuators = []
  for a in range(mjm.nu):
    joint = mjm.joint(int(mjm.actuator_trnid[a, 0])).name
    actuators.append({
      "name": mjm.actuator(a).name, "joint": joint, "kp": float(mjm.actuator_gainprm[a, 0]),
      "kd": float(-mjm.actuator_biasprm[a, 2]), "effort": [float(v) for v in mjm.actuator_forcerange[a]],
      "default_target": float(mjm.key_ctrl[0, a]), "action_index": joints.index(joint) if joint in joints else None,
    })  # fmt: skip
  layout = task.obs_layout
  blocks = [{"name": b.name, "offset": layout.offset(b.name), "size": b.size, "scale": 1.0} for b in layout.terms]
  gait = None
  if description is not None:
    gait = {"period_s": float(task.cfg.gait_period_s), "feet": list(description.feet),
            "phase_offsets": [float(x) for x in description.gait_phase_offsets],
            "clock": "phi advances by control_period_s / period_s each policy step, after the physics; foot f's "
                     "block holds cos and sin of 2 pi (phi + offset_f)"}  # fmt: skip
  cfg = payload.get("config", {})
  return {
    "format": SIDECAR_FORMAT,
    "task": task.name,
    "robot": description.name if description is not None else None,
    "task_config": task_config if task_config is not None else {name: cfg.get(name, {}) for name in _sections(payload)},
    "observation": {
      "size": task.num_obs,
      "blocks": blocks,
      "dtype": "float32",
      "normalizer": "folded into the ONNX graph: feed the raw observation",
    },  # fmt: skip
    "actions": {
      "size": task.num_actions,
      "joints": joints,
      "scale": float(task.action_scale),
      "clip": float(task.action_clip),
      "default_pose": {j: float(key[qadr[j]]) for j in joints},
      "target": "PD position target of joint k = default_pose[k] + scale * clip(actions[k], -clip, clip)",
    },  # fmt: skip
    "robot_joints": list(description.joint_limits()) if description is not None else [],
    "actuators": actuators,
    "timing": {
      "timestep_s": float(mjm.opt.timestep),
      "decimation": int(env.cfg.decimation),
      "control_period_s": float(env.policy_dt),
      "episode_length_s": float(env.cfg.episode_length_s),
    },  # fmt: skip
    "solver": {
      "integrator": int(mjm.opt.integrator),
      "iterations": int(mjm.opt.iterations),
      "ls_iterations": int(mjm.opt.ls_iterations),
      "cone": int(mjm.opt.cone),
    },  # fmt: skip
    "gait": gait,
    "commands": (
      {
        "names": ["v_x", "v_y", "w_z"],
        "units": ["m/s", "m/s", "rad/s"],
        "frame": "base",
        "lo": list(task.command_range()[0]),
        "hi": list(task.command_range()[1]),
      }
      if isinstance(task, Commanded)
      else None
    ),  # fmt: skip
    "versions": {
      "catwarp": catwarp.__version__,
      "mujoco": mujoco.__version__,
      "example_robot_data": package_version("example-robot-data"),
    },
    "checkpoint": {
      "path": str(checkpoint),
      "iteration": payload.get("iteration"),
      "task": payload.get("task"),  # the task it was trained on (another than "task" with export's task)
      "provenance": payload.get("provenance"),  # the run's training processes (catwarp/provenance.py)
    },
  }


def _sections(payload: dict) -> tuple[str, ...]:
  from catwarp.tasks import task_entry

  return task_entry(payload["task"]).sections()


def export(
  checkpoint: str, out: str | pathlib.Path, task: str | None = None, symmetrize: bool = False
) -> tuple[pathlib.Path, pathlib.Path]:
  """Write OUT/policy.onnx and OUT/policy.json for `checkpoint` (a model.pt or a run folder). With
  `task` (another registered task's name), the sidecar describes that task with its default options
  and the checkpoint's actor, where the actor fits it (evaluate.policy_interface): a g1-flat policy
  on g1-rough's terrain, say. With `symmetrize`, the ONNX model is the actor mirror-symmetrised (as
  `catwarp eval --symmetrize` acts) and the sidecar's onnx entry says so."""
  import onnx

  from catwarp.checkpoints import config_to_dict, load_checkpoint
  from catwarp.evaluate import env_and_policy_from_checkpoint
  from catwarp.tasks import task_entry

  out = pathlib.Path(out)
  out.mkdir(parents=True, exist_ok=True)
  payload = load_checkpoint(checkpoint)
  other = task is not None and task != payload["task"]
  env, policy = env_and_policy_from_checkpoint(
    checkpoint, 1, "cpu", task=task if other else None, symmetrize=symmetrize
  )
  policy, mirror = (policy.policy, policy.mirror) if symmetrize else (policy, None)
  task_config = None
  if other:  # the options env_and_policy_from_checkpoint built the other task with: its defaults
    entry = task_entry(task)
    defaults = entry.config()
    task_config = config_to_dict(**{name: getattr(defaults, name) for name in entry.sections()})
  model_path, side_path = out / "policy.onnx", out / "policy.json"
  tmp = out / ".policy.onnx.tmp"
  onnx.save(actor_onnx(policy, mirror=mirror), str(tmp))
  tmp.replace(model_path)
  facts = sidecar(env, payload, checkpoint, task_config)
  facts["onnx"] = {"file": model_path.name, "sha256": _sha256(model_path), "input": "obs", "output": "actions",
                   "symmetrised": symmetrize}  # fmt: skip
  from catwarp.records import write_json

  write_json(side_path, facts)
  return model_path, side_path


@dataclasses.dataclass(frozen=True)
class Sidecar:
  """The sidecar as read back, checked for what the MuJoCo player needs."""

  raw: dict

  @classmethod
  def load(cls, path: str | pathlib.Path) -> Sidecar:
    path = pathlib.Path(path)
    try:
      raw = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
      raise ValueError(f"--sidecar {path}: not a readable sidecar ({e})") from None
    if raw.get("format") != SIDECAR_FORMAT:
      raise ValueError(f"--sidecar {path}: format {raw.get('format')!r}, this catwarp reads {SIDECAR_FORMAT}")
    for key in ("task", "observation", "actions", "actuators", "timing"):
      if key not in raw:
        raise ValueError(f"--sidecar {path}: it has no {key!r}")
    blocks = raw["observation"]["blocks"]
    if sum(b["size"] for b in blocks) != raw["observation"]["size"]:
      raise ValueError(f"--sidecar {path}: its observation blocks do not add up to its size")
    return cls(raw)

  def check_policy(self, path: str | pathlib.Path) -> None:
    """The ONNX file is the one this sidecar was written with (its sha256): a policy and another
    export's layout cannot be mixed up."""
    want = self.raw.get("onnx", {}).get("sha256")
    if want is not None and _sha256(pathlib.Path(path)) != want:
      raise ValueError(
        f"--policy {path} is not the policy its sidecar describes (sha256 differs): export them together"
      )
