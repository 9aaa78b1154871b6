"""The G1 and Solo-12 built with MjSpec against their URDFs."""

import pathlib

import mujoco
import numpy as np
import pytest

from catwarp.robots import g1
from catwarp.robots import urdf as urdf_io


def test_joints_limits_and_mass_match_urdf(g1_model):
  m = g1_model
  limits = urdf_io.read_joint_limits(g1.urdf_path())
  assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
  hinges = [m.joint(j).name for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
  assert hinges == list(limits)  # same names, same order as the URDF
  assert len(hinges) == 29
  for name, lim in limits.items():
    j = m.joint(name).id
    np.testing.assert_allclose(m.jnt_range[j], [lim.lower, lim.upper], atol=1e-6)
    a = m.actuator(name.removesuffix("_joint")).id
    np.testing.assert_allclose(m.actuator_forcerange[a], [-lim.effort, lim.effort])
    assert m.actuator_trnid[a, 0] == j
  np.testing.assert_allclose(m.body_mass.sum(), urdf_io.read_total_mass(g1.urdf_path()), rtol=1e-6)


def test_pd_actuators_implement_eq4(g1_model):
  m = g1_model
  for name in g1.LEG_JOINTS:
    a = m.actuator(name.removesuffix("_joint")).id
    gains = g1.pd_gains(name)
    # position actuator: force = kp * ctrl - kp * q - kd * qdot
    assert m.actuator_gainprm[a, 0] == gains.kp
    np.testing.assert_allclose(m.actuator_biasprm[a, :3], [0.0, -gains.kp, -gains.kd])


def test_primitive_colliders_imu_and_standing_keyframe(g1_model):
  m = g1_model
  assert m.nmesh == 0
  types = set(m.geom_type.tolist())
  assert mujoco.mjtGeom.mjGEOM_MESH not in types
  feet = [g for g in range(m.ngeom) if "_foot_" in m.geom(g).name]
  assert len(feet) == 8 and all(m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE for g in feet)
  for sensor in ("imu_gyro", "imu_linvel", "imu_quat", "imu_acc"):
    assert m.sensor(sensor).id >= 0
  d = mujoco.MjData(m)
  mujoco.mj_resetDataKeyframe(m, d, m.key("stand").id)
  mujoco.mj_forward(m, d)
  soles = [d.geom_xpos[g][2] - m.geom_size[g][0] for g in feet]
  assert 0.0 < min(soles) < 0.005  # lowest sole just above the floor
  assert 0.7 < d.qpos[2] < 0.85
  assert d.ncon == 0  # nothing but the feet near the ground, not yet touching
  for name, q in g1.DEFAULT_POSE.items():
    assert d.qpos[m.jnt_qposadr[m.joint(name).id]] == q


def test_missing_robot_file_is_a_clear_error():
  import pytest

  with pytest.raises(urdf_io.RobotPackageError, match="no file"):
    urdf_io.robot_file("no_such_robot/robot.urdf")


def test_the_imu_can_be_left_out_without_changing_the_dynamics():
  from catwarp.robots.g1 import G1Options, build_model

  models = [build_model(G1Options(imu=imu)) for imu in (True, False)]
  assert models[0].nsensor == 4 and models[1].nsensor == 0
  qpos = []
  for m in models:
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("stand").id)
    d.ctrl[:] = m.key_ctrl[0] + 0.05
    for _ in range(50):
      mujoco.mj_step(m, d)
    qpos.append(d.qpos.copy())
  np.testing.assert_array_equal(qpos[0], qpos[1])  # sensors only read the state


def test_the_arms_colliders_can_be_left_out_without_changing_the_standing_robot():
  """G1Options(arm_contacts=False), g1-rough's: no collider on the arms (shoulders to hands: 16 of 40),
  every other collider and every body's mass and inertia as before, and a robot standing on its feet
  moves as with them."""
  from catwarp.robots.g1 import ARM_LINKS, G1Options, build_model

  full, armless = build_model(G1Options()), build_model(G1Options(arm_contacts=False))
  on_arm = lambda m, g: m.body(m.geom_bodyid[g]).name.endswith(ARM_LINKS)  # noqa: E731
  assert sum(on_arm(full, g) for g in range(full.ngeom)) == 16 and full.ngeom == 40
  assert armless.ngeom == 24 and not any(on_arm(armless, g) for g in range(armless.ngeom))
  kept = {full.geom(g).name: g for g in range(full.ngeom) if not on_arm(full, g)}
  assert sorted(kept) == sorted(armless.geom(g).name for g in range(armless.ngeom))
  for name, g in kept.items():
    h = armless.geom(name).id
    np.testing.assert_array_equal(full.geom_size[g], armless.geom_size[h])
    assert (full.geom_contype[g], full.geom_conaffinity[g]) == (armless.geom_contype[h], armless.geom_conaffinity[h])
  np.testing.assert_array_equal(full.body_mass, armless.body_mass)
  np.testing.assert_array_equal(full.body_inertia, armless.body_inertia)
  qpos = []
  for m in (full, armless):
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("stand").id)
    for _ in range(100):
      mujoco.mj_step(m, d)
    qpos.append(d.qpos.copy())
  np.testing.assert_allclose(qpos[0], qpos[1], atol=1e-9)  # only the feet touch the floor


def test_sole_points_are_spaced_evenly_from_heel_to_toe_on_each_side():
  heel_l, heel_r, toe_l, toe_r = [np.array(p) for p in ([-0.05, 0.025, -0.02], [-0.05, -0.025, -0.02],
                                                         [0.12, 0.03, -0.02], [0.12, -0.03, -0.02])]  # fmt: skip
  pts = [heel_l, heel_r, toe_l, toe_r]
  assert [p.tolist() for p in g1.sole_points(pts, 2)] == [p.tolist() for p in pts]
  out = g1.sole_points(pts, 4)
  assert len(out) == 8 and all(np.array_equal(a, b) for a, b in zip(out[:4], pts))
  ref = [heel_l + (toe_l - heel_l) * f for f in (1 / 3, 2 / 3)] + [
    heel_r + (toe_r - heel_r) * f for f in (1 / 3, 2 / 3)
  ]
  np.testing.assert_allclose(np.array(out[4:]), np.array(ref), atol=1e-12)
  np.testing.assert_allclose(out[4], [1 / 3 * 0.12 + 2 / 3 * -0.05, 0.025 + (0.005 / 3), -0.02], atol=1e-12)
  with pytest.raises(ValueError, match="sole_spheres"):
    g1.sole_points(pts, 1)
  with pytest.raises(ValueError, match="heel and a toe"):
    g1.sole_points([heel_l, heel_r], 3)


def test_more_sole_spheres_keep_the_urdfs_four_and_the_standing_robot():
  """G1Options(sole_spheres=3): a third sphere mid-sole on each side, the URDF's four spheres where
  they were, the same masses, and a robot standing on flat ground still stands on its soles."""
  from catwarp.robots.g1 import G1Options, build_model

  base, more = build_model(G1Options()), build_model(G1Options(sole_spheres=3))
  feet = lambda m, side: [g for g in range(m.ngeom) if m.geom(g).name.startswith(f"{side}_foot_")]  # noqa: E731
  for side in ("left", "right"):
    old, new = feet(base, side), feet(more, side)
    assert len(old) == 4 and len(new) == 6
    np.testing.assert_array_equal(base.geom_pos[old], more.geom_pos[new[:4]])
    mid = more.geom_pos[new[4:]]
    np.testing.assert_allclose(mid[:, 0], 0.5 * (base.geom_pos[old][:, 0].min() + base.geom_pos[old][:, 0].max()))
    np.testing.assert_allclose(mid[:, 2], base.geom_pos[old][0, 2])  # the sole's height
  np.testing.assert_array_equal(base.body_mass, more.body_mass)
  d = mujoco.MjData(more)
  mujoco.mj_resetDataKeyframe(more, d, more.key("stand").id)
  for _ in range(200):
    mujoco.mj_step(more, d)
  assert 0.7 < d.qpos[2] < 0.85
  touching = {more.geom(g).name for c in d.contact[: d.ncon] for g in (c.geom1, c.geom2)} - {"floor"}
  assert touching and all("_foot_" in n for n in touching)
  with pytest.raises(ValueError, match="--robot.sole-spheres"):
    G1Options(sole_spheres=1).validate()


def test_solo12_model_feet_limits_and_standing_keyframe():
  from catwarp.robots import solo12

  m = solo12.build_model()
  path = solo12.urdf_path()
  hinges = [m.joint(j).name for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
  assert hinges == list(urdf_io.read_joint_limits(path)) == list(solo12.JOINTS)
  np.testing.assert_allclose(m.body_mass.sum(), urdf_io.read_total_mass(path), rtol=1e-6)
  assert m.nmesh == 0 and m.nu == 12
  for j in solo12.JOINTS:
    a = m.actuator(j).id
    np.testing.assert_allclose(m.actuator_forcerange[a], [-solo12.ACTUATOR_EFFORT, solo12.ACTUATOR_EFFORT])
    np.testing.assert_allclose(m.actuator_biasprm[a, :3], [0.0, -solo12.GAINS.kp, -solo12.GAINS.kd])
  feet = [g for g in range(m.ngeom) if "_foot_" in m.geom(g).name]
  assert [m.body(m.geom_bodyid[g]).name for g in feet] == list(solo12.FEET)  # one ball per foot body
  d = mujoco.MjData(m)
  mujoco.mj_resetDataKeyframe(m, d, m.key("stand").id)
  mujoco.mj_forward(m, d)
  soles = np.array([d.geom_xpos[g][2] - m.geom_size[g][0] for g in feet])
  np.testing.assert_allclose(soles, 0.002, atol=1e-4)  # the four balls 2 mm above the floor, level
  assert d.ncon == 0 and 0.25 < d.qpos[2] < 0.35
  # the shins stop short of the balls: a leg's colliders touch the floor only through its foot
  for _ in range(200):
    mujoco.mj_step(m, d)
  touching = {m.geom(c.geom2 if c.geom1 == 0 else c.geom1).name for c in d.contact[: d.ncon]}
  assert touching == {f"{leg}_foot_0" for leg in solo12.LEGS}


def _primitive(m, g):
  """Geom g of the compiled model as a robots.spec.Primitive in its body's frame."""
  from catwarp.robots.spec import Primitive

  rot = np.zeros(9)
  mujoco.mju_quat2Mat(rot, m.geom_quat[g])
  rot = rot.reshape(3, 3)
  if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:  # along the geom's z, half length size[1]
    half = rot[:, 2] * m.geom_size[g][1]
    return Primitive(
      "capsule", fromto=np.concatenate([m.geom_pos[g] - half, m.geom_pos[g] + half]), radius=m.geom_size[g][0]
    )
  assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
  return Primitive("box", pos=m.geom_pos[g], rot=rot, half=m.geom_size[g].copy())


def test_the_upper_body_colliders_cover_its_meshes_and_the_legs_are_as_before(g1_model):
  """Every vertex of every upper-body link's meshes (visual ones too: the waist and shoulder links
  have no others, the hands and the head are fused fixed links) lies within UPPER_BODY_TOL of that
  link's colliders; the hole between pelvis and torso is filled (the waist), the rubber hands are
  there to press a box; pelvis, legs and feet keep one capsule per link and four spheres per foot."""
  from catwarp.robots import spec as robot_spec

  m = g1_model
  text = robot_spec.urdf_with_free_base(g1.urdf_path(), g1.PELVIS, g1.MESH_PREFIX, keep_visual=True)
  visuals = mujoco.MjSpec.from_string(text)
  visuals.compiler.fusestatic = True
  mv = visuals.compile()
  worst = {}
  for link in g1.UPPER_BODY:
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body(link).id]
    assert geoms, f"{link} has no collider"
    meshes = robot_spec.mesh_points_by_mesh(mv, mv.body(link).id)
    assert meshes, f"{link} has no mesh to cover"
    for name, verts in meshes.items():
      outside = np.min([_primitive(m, g).distance(verts) for g in geoms], axis=0)
      worst[(link, name)] = float(outside.max())
  assert max(worst.values()) <= g1.UPPER_BODY_TOL + 1e-6, {k: v for k, v in worst.items() if v > g1.UPPER_BODY_TOL}
  assert ("left_wrist_yaw_link", "left_rubber_hand") in worst and ("torso_link", "head_link") in worst
  # the hands: a face of at least 10 x 4 cm to press with
  hand = _primitive(m, max((g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body("left_wrist_yaw_link").id),
                           key=lambda g: np.prod(m.geom_size[g])))  # fmt: skip
  assert hand.kind == "box" and sorted(2 * hand.half)[1:] >= [0.04, 0.1]
  for link in ("pelvis", *(n for n in (m.body(b).name for b in range(m.nbody)) if "hip" in n or "knee" in n)):
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body(link).id]
    assert len(geoms) == 1 and m.geom_type[geoms[0]] == mujoco.mjtGeom.mjGEOM_CAPSULE, link


def test_covering_primitives_of_hand_made_point_clouds():
  from catwarp.robots.spec import covering_primitive

  rng = np.random.default_rng(0)
  # a slab 0.2 x 0.1 x 0.04 m, turned about z: a box of that size on its own axes, every point inside
  c, s = np.cos(0.5), np.sin(0.5)
  rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
  slab = rng.uniform(-1, 1, (4000, 3)) * [0.1, 0.05, 0.02] @ rot.T + [0.3, 0.0, 0.1]
  box = covering_primitive(slab, tol=0.01)
  assert box.kind == "box" and box.distance(slab).max() < 1e-9
  np.testing.assert_allclose(np.sort(2 * box.half), [0.04, 0.1, 0.2], atol=0.005)
  # a rod of radius 3 cm and 0.3 m: a capsule, no point more than tol outside, not much fatter
  t, a = rng.uniform(-0.15, 0.15, 3000), rng.uniform(0, 2 * np.pi, 3000)
  rod = np.stack([0.03 * np.cos(a), 0.03 * np.sin(a), t], 1)
  cap = covering_primitive(rod, tol=0.01)
  assert cap.kind == "capsule" and cap.distance(rod).max() <= 0.01 + 1e-9 and 0.02 <= cap.radius <= 0.03
  assert cap.volume < 1.3 * np.pi * 0.03**2 * 0.3


@pytest.mark.parametrize("robot", ["g1", "solo12"])
def test_the_mesh_collider_set_is_the_urdfs_collision_geometry(robot):
  """--robot.collision meshes: outside the feet, one collider per `<collision>` element of the URDF
  (its meshes by file, its cylinders), each a robot collider like the fitted ones; the feet's
  spheres, the masses, the keyframe and the actuators are the primitive model's."""
  import dataclasses
  import re

  from catwarp.robots import solo12
  from catwarp.robots import spec as robot_spec
  from catwarp.robots.g1 import G1
  from catwarp.robots.solo12 import SOLO12

  desc = {"g1": G1, "solo12": SOLO12}[robot]
  path = {"g1": g1.urdf_path, "solo12": solo12.urdf_path}[robot]()
  prim = desc.build_model(desc.options())
  m = desc.build_model(dataclasses.replace(desc.options(), collision="meshes"))
  want = []  # the URDF's collision elements outside the feet: ("mesh", file stem) or (kind, "")
  for link, body in re.findall(r'<link name="([^"]+)">(.*?)</link>', path.read_text(), re.S):
    if link in desc.feet:
      continue
    for col in re.findall(r"<collision>(.*?)</collision>", body, re.S):
      kind, attrs = re.search(r"<(mesh|box|cylinder|sphere)\b([^>]*)>", col).groups()
      stem = pathlib.Path(re.search(r'filename="([^"]+)"', attrs).group(1)).stem if kind == "mesh" else ""
      want.append((kind, stem))
  kinds = {int(mujoco.mjtGeom.mjGEOM_MESH): "mesh", int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
           int(mujoco.mjtGeom.mjGEOM_BOX): "box", int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere"}  # fmt: skip
  body_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0 and "_foot_" not in m.geom(g).name]
  got = [(kinds[int(m.geom_type[g])], m.mesh(m.geom_dataid[g]).name if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH else "")
         for g in body_geoms]  # fmt: skip
  assert sorted(got) == sorted(want) and any(k == "mesh" for k, _ in got)
  for g in body_geoms:
    assert (m.geom_contype[g], m.geom_conaffinity[g], m.geom_group[g]) == (0, 1, robot_spec.ROBOT_GROUP)
  feet = lambda model: [(model.geom(g).name, *model.geom_pos[g], model.geom_size[g][0], model.geom_bodyid[g])  # noqa: E731
                        for g in range(model.ngeom) if "_foot_" in model.geom(g).name]  # fmt: skip
  assert feet(m) == feet(prim)
  for name in ("body_mass", "body_inertia", "body_ipos", "key_qpos", "key_ctrl", "actuator_gainprm", "actuator_biasprm",
               "actuator_forcerange", "dof_armature", "jnt_range"):  # fmt: skip
    np.testing.assert_array_equal(getattr(m, name), getattr(prim, name), err_msg=name)
  d = mujoco.MjData(m)
  mujoco.mj_resetDataKeyframe(m, d, 0)
  mujoco.mj_forward(m, d)
  assert d.ncon == 0  # standing 2 mm above the floor on its foot spheres, as the primitive model
  with pytest.raises(ValueError, match="--robot.collision must be one of primitives, meshes"):
    dataclasses.replace(desc.options(), collision="hulls").validate()
