"""Pictures of a MuJoCo C rollout as the robot looks, for `catwarp play --video`.

The simulated model has colliders, not the robot's look. `render_model` builds a render-only model
beside it: the simulated world body's geoms (heightfields with their heights, borders, any other
static geom; a checker floor where the simulated one is a plane), and one mocap body per simulated
body carrying that body's shapes from catwarp/scene.py (the robot package's visual meshes, or the
colliders for a body without any: a box, a pillar), with the colliders themselves as well when asked.
A frame is the simulated model's body poses (xpos, xquat) written into the mocap bodies, so the
render model never simulates. `follow_camera` smooths the base's path into the camera's look-at
point; a spot light above that point goes with it.
"""

from __future__ import annotations

import mujoco
import numpy as np

from catwarp.scene import MESH_CELL, SceneGeometry, scene_geometry

COLLIDER_GROUP = 3
"""The render model's geom group of the colliders (drawn only with colliders=True)."""


def _add_shape(spec: mujoco.MjSpec, body: mujoco.MjsBody, name: str, verts, faces, color, group: int) -> None:
  mesh = spec.add_mesh(name=name, uservert=np.asarray(verts, np.float64).ravel(), userface=np.asarray(faces).ravel())
  mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL  # open surfaces too: only the frame is needed
  body.add_geom(
    type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, rgba=[*(np.asarray(color) / 255.0), 1.0], group=group,
    contype=0, conaffinity=0, mass=0, density=0,
  )  # fmt: skip


def render_model(
  mjm: mujoco.MjModel,
  visuals: mujoco.MjModel | None,
  colliders: bool = False,
  size: tuple[int, int] = (480, 360),
  cell: float = MESH_CELL,
) -> mujoco.MjModel:
  """The render-only model of simulated model `mjm` (bodies 1.. become mocap bodies of the same ids)
  with the visual meshes of `visuals` (the robot with its package's meshes, bodies matched by name,
  clustered to `cell` m as the viewer's: a quarter of the G1's triangles, half the software render
  time per frame; None: the colliders are the look) and, with `colliders`, the colliders in group
  COLLIDER_GROUP; offscreen buffers of at least `size` (width, height)."""
  scene: SceneGeometry = scene_geometry(mjm, visuals, cell=cell)
  spec = mujoco.MjSpec()
  spec.compiler.degree = False
  spec.visual.global_.offwidth = max(640, size[0])
  spec.visual.global_.offheight = max(480, size[1])
  spec.visual.quality.shadowsize = 4096
  spec.visual.map.zfar = 200.0  # x the model's extent: the floor reaches the horizon
  spec.visual.map.fogstart, spec.visual.map.fogend = 4.0, 40.0  # x the extent; fog hides the floor's far edge
  spec.visual.rgba.fog = [0.12, 0.14, 0.18, 1.0]
  spec.visual.headlight.ambient = [0.25, 0.25, 0.25]
  spec.visual.headlight.diffuse = [0.35, 0.35, 0.35]
  spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                   rgb1=[0.55, 0.65, 0.78], rgb2=[0.12, 0.14, 0.18], width=256, height=256)  # fmt: skip
  spec.add_texture(name="checker", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                   rgb1=[0.42, 0.45, 0.5], rgb2=[0.32, 0.35, 0.4], width=512, height=512)  # fmt: skip
  floor = spec.add_material(name="floor", texrepeat=[2.0, 2.0], texuniform=True, reflectance=0.05)
  floor.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "checker"
  world = spec.worldbody
  hfields = []
  for g in np.flatnonzero(mjm.geom_bodyid == 0):
    kind = mjm.geom_type[g]
    common = dict(pos=mjm.geom_pos[g], quat=mjm.geom_quat[g], rgba=mjm.geom_rgba[g], contype=0, conaffinity=0)
    if kind == mujoco.mjtGeom.mjGEOM_PLANE:
      world.add_geom(type=kind, size=[0, 0, 0.05], material="floor", **{**common, "rgba": [1, 1, 1, 1]})
    elif kind == mujoco.mjtGeom.mjGEOM_HFIELD:
      h = int(mjm.geom_dataid[g])
      name = f"hfield_{h}"
      nrow, ncol = int(mjm.hfield_nrow[h]), int(mjm.hfield_ncol[h])
      spec.add_hfield(name=name, size=mjm.hfield_size[h], nrow=nrow, ncol=ncol, userdata=np.zeros(nrow * ncol).tolist())
      world.add_geom(type=kind, hfieldname=name, **common)
      hfields.append(h)
    else:
      world.add_geom(type=kind, size=mjm.geom_size[g], **common)
  bodies = [world.add_body(name=f"mocap_{b}", mocap=True) for b in range(1, mjm.nbody)]
  for i, s in enumerate(scene.shapes):
    if s.layer == "visual" or colliders:
      group = 0 if s.layer == "visual" else COLLIDER_GROUP
      _add_shape(spec, bodies[s.body - 1], f"shape_{i}", s.vertices, s.faces, s.color, group)
  world.add_light(name="follow", pos=[0, 0, 4], dir=[0, 0, -1], cutoff=50, exponent=2, castshadow=True,
                  diffuse=[0.75, 0.75, 0.75], specular=[0.2, 0.2, 0.2])  # fmt: skip
  model = spec.compile()
  for h in hfields:  # MuJoCo normalises a spec's heights: the compiled values go in as they are
    n = int(mjm.hfield_nrow[h] * mjm.hfield_ncol[h])
    model.hfield_data[model.hfield_adr[h] : model.hfield_adr[h] + n] = mjm.hfield_data[
      mjm.hfield_adr[h] : mjm.hfield_adr[h] + n
    ]
  return model


def body_poses(mjm: mujoco.MjModel, qpos: np.ndarray) -> np.ndarray:
  """(T, nbody - 1, 7) every body's pose but the world's (x, y, z, qw, qx, qy, qz) for each state
  qpos (T, nq) of the simulated model (its kinematics)."""
  d = mujoco.MjData(mjm)
  out = np.zeros((len(qpos), mjm.nbody - 1, 7))
  for t, q in enumerate(np.asarray(qpos)):
    d.qpos[:] = q
    mujoco.mj_kinematics(mjm, d)
    out[t, :, :3], out[t, :, 3:] = d.xpos[1:], d.xquat[1:]
  return out


def follow_camera(base_xyz: np.ndarray, dt: float, tau: float = 0.5) -> np.ndarray:
  """(T, 3) look-at points that follow the base positions (T, 3) sampled every dt s: an exponential
  moving average with time constant tau s, starting on the first position."""
  base_xyz = np.asarray(base_xyz, np.float64)
  a = 1.0 - np.exp(-dt / tau)
  out = np.empty_like(base_xyz)
  out[0] = base_xyz[0]
  for t in range(1, len(base_xyz)):
    out[t] = out[t - 1] + a * (base_xyz[t] - out[t - 1])
  return out


RENDER_SCRIPT = """
import sys, numpy as np, mujoco
from PIL import Image
model, poses, lookat, out, width, height, fps = sys.argv[1:8]
width, height, fps = int(width), int(height), float(fps)
m = mujoco.MjModel.from_binary_path(model)
d = mujoco.MjData(m)
poses, lookat = np.load(poses), np.load(lookat)
mocap = m.body_mocapid[1:]
cam = mujoco.MjvCamera()
cam.type = mujoco.mjtCamera.mjCAMERA_FREE
cam.distance, cam.elevation, cam.azimuth = 2.8, -15.0, 135.0
light = m.light("follow").id
OPTION = mujoco.MjvOption()
OPTION.geomgroup[3] = 1  # the colliders, where the model has them
frames = []
with mujoco.Renderer(m, height, width) as r:
  for pose, target in zip(poses, lookat):
    d.mocap_pos[mocap], d.mocap_quat[mocap] = pose[:, :3], pose[:, 3:]
    m.light_pos[light] = target + [-0.8, 0.8, 3.5]
    m.light_dir[light] = -np.array([-0.8, 0.8, 3.5]) / np.linalg.norm([-0.8, 0.8, 3.5])
    mujoco.mj_forward(m, d)
    cam.lookat[:] = target
    r.update_scene(d, camera=cam, scene_option=OPTION)
    r.scene.flags[mujoco.mjtRndFlag.mjRND_FOG] = 1
    frames.append(r.render().copy())
if out.endswith(".gif"):
  ims = [Image.fromarray(f).quantize(colors=128) for f in frames]
  ims[0].save(out, save_all=True, append_images=ims[1:], duration=int(round(1000 / fps)), loop=0)
else:
  import imageio_ffmpeg
  w = imageio_ffmpeg.write_frames(out, (width, height), fps=fps)
  w.send(None)
  for f in frames:
    w.send(np.ascontiguousarray(f))
  w.close()
print(len(frames))
"""
"""The child process that renders (its GL backend, MUJOCO_GL, must be set before MuJoCo loads)."""
