"""Locate robot descriptions shipped by example-robot-data and read the facts we need from a URDF."""

from __future__ import annotations

import dataclasses
import importlib.util
import pathlib
import xml.etree.ElementTree as ET


class RobotPackageError(RuntimeError):
  """example-robot-data (or one of its files) is missing."""


def robots_root() -> pathlib.Path:
  """Folder `.../cmeel.prefix/share/example-robot-data/robots` of the installed package."""
  spec = importlib.util.find_spec("cmeel")
  candidates = []
  if spec is not None and spec.submodule_search_locations:
    for loc in spec.submodule_search_locations:
      candidates.append(pathlib.Path(loc).parent / "cmeel.prefix")
  import site
  import sys

  for p in [*site.getsitepackages(), site.getusersitepackages(), *sys.path]:
    candidates.append(pathlib.Path(p) / "cmeel.prefix")
  for prefix in candidates:
    root = prefix / "share" / "example-robot-data" / "robots"
    if root.is_dir():
      return root
  raise RobotPackageError(
    "example-robot-data is not installed (no cmeel.prefix/share/example-robot-data/robots found); "
    "install it with `pip install example-robot-data==6.0.0`"
  )


def robot_file(relpath: str) -> pathlib.Path:
  path = robots_root() / relpath
  if not path.is_file():
    raise RobotPackageError(f"example-robot-data has no file {relpath} (looked in {robots_root()})")
  return path


@dataclasses.dataclass(frozen=True)
class JointLimits:
  lower: float
  upper: float
  effort: float
  velocity: float


def read_joint_limits(urdf: pathlib.Path) -> dict[str, JointLimits]:
  """Limits of every revolute joint, by name, in file order."""
  tree = ET.parse(urdf)
  out: dict[str, JointLimits] = {}
  for joint in tree.getroot().iter("joint"):
    if joint.get("type") != "revolute":
      continue
    lim = joint.find("limit")
    assert lim is not None, joint.get("name")
    out[joint.get("name")] = JointLimits(
      float(lim.get("lower")), float(lim.get("upper")), float(lim.get("effort")), float(lim.get("velocity"))
    )
  return out


def read_total_mass(urdf: pathlib.Path) -> float:
  tree = ET.parse(urdf)
  return sum(float(m.get("value")) for m in tree.getroot().iter("mass"))


def read_fixed_joint_origin(urdf: pathlib.Path, name: str) -> tuple[float, float, float]:
  tree = ET.parse(urdf)
  for joint in tree.getroot().iter("joint"):
    if joint.get("name") == name:
      origin = joint.find("origin")
      return tuple(float(v) for v in origin.get("xyz").split())  # type: ignore[return-value]
  raise RobotPackageError(f"{urdf.name} has no joint {name}")
