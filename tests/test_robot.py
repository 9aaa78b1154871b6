"""The G1 built with MjSpec against its URDF."""

import mujoco
import numpy as np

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
