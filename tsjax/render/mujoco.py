"""MuJoCo backend: an MJCF model per scene (``scene_xml``) and a reusable offscreen renderer.

``scene_xml`` is also the robot's starting point: every object is a body ``obj{i}`` with a
free joint ``obj{i}_joint`` and geoms ``obj{i}_p{k}`` (one per part, masses split by volume),
on a static table geom ``table`` (top at z = table_z) above a ``floor``; the camera ``top``
is THE camera of ``tsjax.camera``. Set ``MUJOCO_GL=egl`` on a headless machine.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from tsjax.render import FLOOR_RGBA, TABLE_HALF, TABLE_HEIGHT, TABLE_RGBA, Observation  # noqa
from tsjax import camera  # noqa: E402
from tsjax.render import check_size  # noqa: E402
from tsjax.render.pybullet import pose_of  # noqa: E402
from tsjax.world.objects import part_volume  # noqa: E402
from tsjax.world.scene import PlacedObject, Scene  # noqa: E402

_KIND = {"box": "box", "cylinder": "cylinder", "capsule": "capsule", "sphere": "sphere",
         "mesh": "mesh"}


def _f(values) -> str:
  return " ".join(f"{float(v):.6g}" for v in values)


def _wxyz(q) -> tuple[float, float, float, float]:
  x, y, z, w = q
  return (w, x, y, z)


def body_xml(i: int, placed: PlacedObject, table_z: float = 0.0) -> tuple[str, list[str]]:
  """MJCF of object ``i``: (the <body> element, its <mesh> assets)."""
  inst = placed.instance
  pos, quat = pose_of(placed, table_z)
  vols = [max(part_volume(p), 1e-9) for p in inst.parts]
  total = sum(vols)
  assets, geoms = [], []
  for k, part in enumerate(inst.parts):
    name = f"obj{i}_p{k}"
    attrs = (f'name="{name}" type="{_KIND[part.kind]}" pos="{_f(part.pos)}" '
             f'quat="{_f(_wxyz(part.quat))}" rgba="{_f(part.rgba)}" '
             f'mass="{inst.mass * vols[k] / total:.6g}" friction="0.8 0.01 0.001" '
             f'condim="4"')
    if part.kind == "mesh":
      verts = " ".join(_f(v) for v in part.vertices)
      assets.append(f'<mesh name="{name}_mesh" vertex="{verts}"/>')
      attrs += f' mesh="{name}_mesh"'
    else:
      attrs += f' size="{_f(part.size)}"'
    geoms.append(f"<geom {attrs}/>")
  body = (f'<body name="obj{i}" pos="{_f(pos)}" quat="{_f(_wxyz(quat))}">'
          f'<freejoint name="obj{i}_joint"/>{"".join(geoms)}</body>')
  return body, assets


def camera_xml(cam: camera.Camera, table_z: float = 0.0) -> str:
  """The MJCF ``<camera name="top">`` of any pinhole ``cam``: MuJoCo's camera x is OpenCV's x
  and its y is OpenCV's -y (it looks down its -z); the intrinsics in pixels
  (``focalpixel``, and ``principalpixel``: the principal point's offset from the image
  centre, +x to the left and +y up in the image)."""
  pose = np.asarray(cam.world_from_camera, np.float64)
  x_axis, y_axis = pose[:3, 0], -pose[:3, 1]
  pos = pose[:3, 3] + (0.0, 0.0, table_z)
  px = cam.width / 2.0 - (cam.cx + 0.5)
  py = cam.height / 2.0 - (cam.cy + 0.5)
  return (f'<camera name="top" pos="{_f(pos)}" xyaxes="{_f(x_axis)} {_f(y_axis)}" '
          f'resolution="{cam.width} {cam.height}" focalpixel="{cam.fx:.10g} {cam.fy:.10g}" '
          f'principalpixel="{px:.10g} {py:.10g}" '
          f'sensorsize="{cam.width * 1e-5:.10g} {cam.height * 1e-5:.10g}"/>')


def scene_xml(scene: Scene, size=camera.DEFAULT_SIZE, table_z: float = 0.0,
              cam: camera.Camera | None = None) -> str:
  """A complete MJCF model of ``scene``: table, floor, lights, camera ``top`` and objects.

  Args:
    scene: the objects and their poses (table frame, z = 0 on the table top).
    size: (H, W) of the images to render (sets the offscreen buffer, 3:4 aspect).
    table_z: world height of the table top.
    cam: any pinhole camera to be ``top`` instead of THE camera (``size`` is then its own).
  """
  h, w = check_size(size) if cam is None else cam.size
  fovy = camera.intrinsics((h, w)).fovy_deg
  eye, _, _ = camera.eye_target_up()
  top = (f'<camera name="top" pos="{eye[0]:.6g} {eye[1]:.6g} {eye[2] + table_z:.6g}"\n'
         f'            xyaxes="0 -1 0 1 0 0" fovy="{fovy:.8g}"/>' if cam is None
         else camera_xml(cam, table_z))
  hx, hy, hz = TABLE_HALF
  bodies, assets = [], []
  for i, obj in enumerate(scene.objects):
    b, a = body_xml(i, obj, table_z)
    bodies.append(b)
    assets.extend(a)
  # Camera frame: x_cam (image right) = -y, y_cam (image up) = +x, looking down -z_cam.
  return f"""<mujoco model="tsjax_scene">
  <compiler angle="degree"/>
  <option timestep="0.002"/>
  <statistic extent="1" center="0 0 {table_z:.6g}"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="{max(w, 64)}" offheight="{max(h, 48)}"/>
    <map znear="{camera.NEAR}" zfar="{camera.FAR}"/>
    <headlight ambient="0.5 0.5 0.5" diffuse="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>
  <default><geom material="matte"/></default>
  <asset>
    <material name="matte" rgba="0.5 0.5 0.5 1" specular="0.05" shininess="0.1"/>
    {"".join(assets)}
  </asset>
  <worldbody>
    <light name="sun" directional="true" pos="0 0 {table_z + 3:.6g}" dir="-0.4 -0.3 -1"
           diffuse="0.25 0.25 0.25" specular="0 0 0" castshadow="false"/>
    <geom name="floor" type="plane" size="3 3 0.1" pos="0 0 {table_z - TABLE_HEIGHT:.6g}"
          rgba="{_f(FLOOR_RGBA)}"/>
    <geom name="table" type="box" size="{hx} {hy} {hz}" pos="0 0 {table_z - hz:.6g}"
          rgba="{_f(TABLE_RGBA)}" friction="0.8 0.01 0.001"/>
    {top}
    {"".join(bodies)}
  </worldbody>
</mujoco>
"""


def segmentation_lut(model: mujoco.MjModel, num_objects: int) -> np.ndarray:
  """[ngeom] int16: our id of each geom (0 table, i + 1 object i, -1 anything else)."""
  lut = np.full(model.ngeom, -1, np.int16)
  lut[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "table")] = 0
  for i in range(num_objects):
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"obj{i}")
    lut[model.geom_bodyid == body] = i + 1
  return lut


class _SwappableRenderer(mujoco.Renderer):
  """``mujoco.Renderer`` that keeps its GL context when it is pointed at a new model."""

  def set_model(self, model: mujoco.MjModel) -> None:
    if self._gl_context:
      self._gl_context.make_current()
    if self._mjr_context:
      self._mjr_context.free()
    self._model = model
    self._scene = mujoco.MjvScene(model=model, maxgeom=model.ngeom + 16)
    self._mjr_context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_50.value)
    mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._mjr_context)
    self._mjr_context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR


class Renderer:
  """Offscreen MuJoCo rendering; the model is rebuilt from ``scene_xml`` for each scene."""

  def __init__(self, size=camera.DEFAULT_SIZE, table_z: float = 0.0,
               cam: camera.Camera | None = None):
    self.size = check_size(size) if cam is None else cam.size
    self.table_z = float(table_z)
    self.cam = cam
    self._renderer: _SwappableRenderer | None = None

  def model(self, scene: Scene) -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_string(scene_xml(scene, self.size, self.table_z, self.cam))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data

  def render(self, scene: Scene) -> Observation:
    """Observation of ``scene`` (see ``tsjax.render.render``)."""
    model, data = self.model(scene)
    return self.render_data(model, data, len(scene.objects))

  def render_data(self, model: mujoco.MjModel, data: mujoco.MjData,
                  num_objects: int) -> Observation:
    """Observation of a model built by ``scene_xml`` in the state ``data``."""
    h, w = self.size
    if self._renderer is None:
      self._renderer = _SwappableRenderer(model, h, w)
    self._renderer.set_model(model)
    r = self._renderer
    r.disable_depth_rendering()
    r.disable_segmentation_rendering()
    r.update_scene(data, camera="top")
    rgb = r.render().copy()
    r.enable_depth_rendering()
    depth = r.render().astype(np.float32)
    r.enable_segmentation_rendering()
    seg_raw = r.render()
    r.disable_segmentation_rendering()
    lut = segmentation_lut(model, num_objects)
    is_geom = seg_raw[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
    seg = np.where(is_geom, lut[np.clip(seg_raw[..., 0], 0, model.ngeom - 1)], -1)
    return Observation(rgb, depth, seg.astype(np.int16))

  def close(self) -> None:
    if self._renderer is not None:
      self._renderer.close()
      self._renderer = None
