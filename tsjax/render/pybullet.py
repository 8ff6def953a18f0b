"""PyBullet backend: bodies from the object kit, and a reusable TinyRenderer camera.

``build_body`` turns a ``PlacedObject`` into ONE rigid PyBullet body (a compound of all its
parts, each part keeping its colour), so physics (``tsjax.world.physics``) and the robot use
the same bodies that are rendered. The body's base frame is the instance's body frame and its
inertial frame coincides with it, so ``getBasePositionAndOrientation`` returns the pose of
the footprint centre directly.
"""

from __future__ import annotations

import atexit
import collections
import hashlib
import math
import os
import shutil
import tempfile

import numpy as np
import pybullet as pb

from tsjax import camera, geometry
from tsjax.render import FLOOR_RGBA, TABLE_HALF, TABLE_HEIGHT, TABLE_RGBA, Observation
from tsjax.render import RenderError, check_size
from tsjax.world.objects import hull_faces
from tsjax.world.scene import Instance, Part, PlacedObject, Scene

LIGHT = dict(lightDirection=(0.4, 0.3, 1.0), lightColor=(1.0, 1.0, 1.0), lightDistance=3.0,
             shadow=0, lightAmbientCoeff=0.55, lightDiffuseCoeff=0.5, lightSpecularCoeff=0.05)
MAX_CACHED_SHAPES = 3000  # instances whose shapes a client keeps before it is reset

_mesh_dirs: dict[int, str] = {}  # pid -> this process's folder of mesh files
_mesh_files: dict = {}
_shape_cache: dict = {}  # (client, Instance) -> (collision id, visual id)


def _remove_mesh_dir(pid: int, path: str) -> None:
  if os.getpid() == pid:  # not in forked children that inherit the handler
    shutil.rmtree(path, ignore_errors=True)


def _mesh_folder() -> str:
  pid = os.getpid()
  if pid not in _mesh_dirs:
    _mesh_dirs[pid] = tempfile.mkdtemp(prefix="tsjax_meshes_")
    atexit.register(_remove_mesh_dir, pid, _mesh_dirs[pid])
  return _mesh_dirs[pid]


def _mesh_file(vertices) -> tuple[str, float]:
  """An OBJ file of the convex hull of ``vertices`` scaled to unit size, and the scale that
  restores it (so uniformly scaled copies of an instance share one file). Files live in a
  temporary folder per process, named by their content."""
  v = np.asarray(vertices, float)
  s = float(np.abs(v).max()) or 1.0
  key = (os.getpid(), tuple(np.round(v / s, 5).ravel()))
  if key not in _mesh_files:
    u = np.asarray(key[1]).reshape(-1, 3)
    faces = hull_faces(u)
    a, b, c = u[faces[:, 0]], u[faces[:, 1]], u[faces[:, 2]]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in u]
    lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in n]
    lines += [f"f {i + 1}//{k + 1} {j + 1}//{k + 1} {l + 1}//{k + 1}"
              for k, (i, j, l) in enumerate(faces)]
    digest = hashlib.sha1(u.tobytes()).hexdigest()[:16]
    path = os.path.join(_mesh_folder(), f"hull_{digest}.obj")
    with open(path + ".tmp", "w") as f:
      f.write("\n".join(lines) + "\n")
    os.replace(path + ".tmp", path)
    _mesh_files[key] = path
  return _mesh_files[key], s


_UNIT_CYLINDER = tuple((math.cos(a), math.sin(a), z) for z in (-1.0, 1.0)
                       for a in np.linspace(0.0, 2 * math.pi, 32, endpoint=False))


def _shape_args(parts: tuple[Part, ...], visual: bool) -> dict:
  """Arguments of create{Collision,Visual}ShapeArray. Visual cylinders are flat-shaded
  32-gon prisms: TinyRenderer smooths a cylinder's cap normals into a cone."""
  args = collections.defaultdict(list)
  for part in parts:
    radius, half, length, fname, scale = 0.0, (0.0, 0.0, 0.0), 0.0, "", (1.0, 1.0, 1.0)
    if part.kind == "box":
      kind, half = pb.GEOM_BOX, part.size
    elif part.kind == "cylinder" and visual:
      fname, _ = _mesh_file(_UNIT_CYLINDER)
      kind, scale = pb.GEOM_MESH, (part.size[0], part.size[0], part.size[1])
    elif part.kind == "cylinder":
      kind, radius, length = pb.GEOM_CYLINDER, part.size[0], 2 * part.size[1]
    elif part.kind == "capsule":
      kind, radius, length = pb.GEOM_CAPSULE, part.size[0], 2 * part.size[1]
    elif part.kind == "sphere":
      kind, radius = pb.GEOM_SPHERE, part.size[0]
    elif part.kind == "mesh":
      fname, s = _mesh_file(part.vertices)
      kind, scale = pb.GEOM_MESH, (s, s, s)
    else:
      raise ValueError(f"unknown part kind {part.kind!r}")
    args["shapeTypes"].append(kind)
    args["radii"].append(radius)
    args["halfExtents"].append(list(half))
    args["lengths"].append(length)
    args["fileNames"].append(fname)
    args["meshScales"].append(list(scale))
    args["pos"].append(list(part.pos))
    args["quat"].append(list(part.quat))
  return args


def _shapes(client: int, instance: Instance) -> tuple[int, int]:
  key = (client, instance)
  if key not in _shape_cache:
    keys = ("shapeTypes", "radii", "halfExtents", "lengths", "fileNames", "meshScales")
    a = _shape_args(instance.parts, visual=False)
    col = pb.createCollisionShapeArray(**{k: a[k] for k in keys},
                                       collisionFramePositions=a["pos"],
                                       collisionFrameOrientations=a["quat"],
                                       physicsClientId=client)
    a = _shape_args(instance.parts, visual=True)
    vis = pb.createVisualShapeArray(**{k: a[k] for k in keys}, visualFramePositions=a["pos"],
                                    visualFrameOrientations=a["quat"], physicsClientId=client)
    if col < 0 or vis < 0:
      raise RuntimeError(f"pybullet could not create the shapes of {instance.category} "
                         f"#{instance.instance_id}")
    _shape_cache[key] = (col, vis)
  return _shape_cache[key]


def forget_client(client: int) -> None:
  """Drop the shape cache of a client (call after resetSimulation or disconnect)."""
  for key in [k for k in _shape_cache if k[0] == client]:
    del _shape_cache[key]


def cached_shapes(client: int) -> int:
  return sum(1 for k in _shape_cache if k[0] == client)


def pose_of(placed: PlacedObject, table_z: float = 0.0):
  """World position and (x, y, z, w) orientation of a placed object's body frame."""
  return ((float(placed.x), float(placed.y), float(placed.z) + table_z),
          geometry.object_quat(placed))


def build_body(client: int, placed: PlacedObject, table_z: float = 0.0, *,
               visual: bool = True, maximal: bool = False) -> int:
  """Create one rigid body for ``placed`` (mass ``instance.mass``) at its pose; returns its id.

  Shapes are cached per (client, instance), so building the same instance again is cheap.
  With ``visual=False`` the body only collides (faster, for physics-only clients);
  ``maximal=True`` makes it a plain rigid body (PyBullet's useMaximalCoordinates).
  """
  col, vis = _shapes(client, placed.instance)
  pos, quat = pose_of(placed, table_z)
  body = pb.createMultiBody(baseMass=placed.instance.mass, baseCollisionShapeIndex=col,
                            baseVisualShapeIndex=vis if visual else -1, basePosition=pos,
                            baseOrientation=quat, useMaximalCoordinates=maximal,
                            physicsClientId=client)
  if visual:
    _paint(client, body, placed.instance, visible=True)
  return body


def build_table(client: int, table_z: float = 0.0) -> tuple[int, int]:
  """The static table (top at z = table_z) and the floor below it; returns their ids."""
  hx, hy, hz = TABLE_HALF
  col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[hx, hy, hz], physicsClientId=client)
  vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[hx, hy, hz], rgbaColor=TABLE_RGBA,
                             physicsClientId=client)
  table = pb.createMultiBody(0.0, col, vis, [0.0, 0.0, table_z - hz], physicsClientId=client)
  fcol = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[3.0, 3.0, 0.01],
                                 physicsClientId=client)
  fvis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[3.0, 3.0, 0.01], rgbaColor=FLOOR_RGBA,
                              physicsClientId=client)
  floor = pb.createMultiBody(0.0, fcol, fvis, [0.0, 0.0, table_z - TABLE_HEIGHT - 0.01],
                             physicsClientId=client)
  return table, floor


def load_scene(client: int, scene: Scene, table_z: float = 0.0) -> list[int]:
  """Build every object of ``scene`` in ``client``; body ids in ``scene.objects`` order."""
  return [build_body(client, obj, table_z) for obj in scene.objects]


def camera_matrices(size, table_z: float = 0.0, cam: camera.Camera | None = None):
  """PyBullet view and projection matrices of THE camera (``camera.eye_target_up``), or of
  ``cam`` (any pinhole ``camera.Camera``; ``size`` is then its own)."""
  if cam is not None:
    return camera_view(cam, table_z), camera_projection(cam)
  h, w = check_size(size)
  eye, target, up = camera.eye_target_up()
  eye = (eye[0], eye[1], eye[2] + table_z)
  target = (target[0], target[1], target[2] + table_z)
  view = pb.computeViewMatrix(eye, target, up)
  proj = list(pb.computeProjectionMatrixFOV(camera.intrinsics((h, w)).fovy_deg, w / h,
                                            camera.NEAR, camera.FAR))
  # TinyRenderer samples pixel corners, not centres: shift the image by half a pixel (in
  # NDC, 1/W and 1/H) so that pixel (r, c) sees camera.pixel_to_table(r + 0.5, c + 0.5).
  proj[8] += 1.0 / w
  proj[9] += 1.0 / h
  return view, proj


def camera_view(cam: camera.Camera, table_z: float = 0.0) -> list[float]:
  """Column-major OpenGL view matrix of ``cam``: (world_from_camera · diag(1, -1, -1))⁻¹,
  OpenGL's camera looking down its -z with y up, the table top at world height table_z."""
  pose = np.array(cam.world_from_camera, np.float64)
  pose[2, 3] += table_z
  gl = pose @ np.diag([1.0, -1.0, -1.0, 1.0])
  return [float(v) for v in np.linalg.inv(gl).T.ravel()]


def camera_projection(cam: camera.Camera) -> list[float]:
  """Column-major OpenGL projection of ``cam``'s intrinsics, pixel (v, u) of OpenCV
  (centres at integers) landing on NDC (1 - 2(v + 0.5)/H, 2(u + 0.5)/W - 1), plus the
  TinyRenderer's half-pixel shift of ``camera_matrices``."""
  w, h, near, far = cam.width, cam.height, camera.NEAR, camera.FAR
  p = np.zeros((4, 4))
  p[0, 0] = 2.0 * cam.fx / w
  p[1, 1] = 2.0 * cam.fy / h
  p[0, 2] = 1.0 - 2.0 * (cam.cx + 0.5) / w + 1.0 / w
  p[1, 2] = 2.0 * (cam.cy + 0.5) / h - 1.0 + 1.0 / h
  p[2, 2] = -(far + near) / (far - near)
  p[2, 3] = -2.0 * far * near / (far - near)
  p[3, 2] = -1.0
  return [float(v) for v in p.T.ravel()]


def depth_to_metres(buffer: np.ndarray) -> np.ndarray:
  """OpenGL depth buffer values in [0, 1] -> z-distance from the camera, metres."""
  near, far = camera.NEAR, camera.FAR
  return (far * near / (far - (far - near) * buffer)).astype(np.float32)


def capture(client: int, size, view, proj, lut_ids: np.ndarray, lut: np.ndarray
            ) -> Observation:
  """Render ``client`` and map body ids to our segmentation ids through (lut_ids -> lut)."""
  h, w = size
  _, _, rgba, depth, seg = pb.getCameraImage(
      w, h, view, proj, renderer=pb.ER_TINY_RENDERER,
      physicsClientId=client, **LIGHT)
  rgb = np.asarray(rgba, np.uint8).reshape(h, w, 4)[..., :3].copy()
  depth = depth_to_metres(np.asarray(depth, np.float32).reshape(h, w))
  seg = np.asarray(seg, np.int64).reshape(h, w)
  table = np.full(int(max(lut_ids.max(initial=0), seg.max(initial=0))) + 2, -1, np.int16)
  table[lut_ids + 1] = lut
  return Observation(rgb, depth, table[seg + 1])


def _paint(client: int, body: int, instance: Instance, visible: bool) -> None:
  for k, part in enumerate(instance.parts):
    rgba = list(part.rgba) if visible else [1.0, 1.0, 1.0, 0.0]
    pb.changeVisualShape(body, -1, shapeIndex=k, rgbaColor=rgba, physicsClientId=client)


class Renderer:
  """A reusable PyBullet DIRECT client and a pool of object bodies.

  Bodies are built once per instance (and per repeated use within a scene) and moved into
  place for each render; unused ones wait far outside the view, fully transparent (which
  TinyRenderer skips: parked bodies cost nothing). The table is flat, covers
  the view and casts no shadow, so it is rendered once: its image fills every pixel where
  no object is hit (or where an object lies below the table top), which gives the same
  pixels as rasterising it again and halves the cost at 96x128. The pool is bounded: past
  ``MAX_CACHED_SHAPES`` instances the client is reset.
  """

  PARK = (1000.0, 1000.0, 0.0)

  def __init__(self, size=camera.DEFAULT_SIZE, table_z: float = 0.0,
               cam: camera.Camera | None = None):
    self.size = check_size(size) if cam is None else cam.size
    self.table_z = float(table_z)
    self.cam = cam
    self.client = pb.connect(pb.DIRECT)
    self._setup()

  def _setup(self) -> None:
    self._view, self._proj = camera_matrices(self.size, self.table_z, self.cam)
    table, floor = build_table(self.client, self.table_z)
    empty = capture(self.client, self.size, self._view, self._proj,
                    np.array([table, floor]), np.array([0, -1], np.int16))
    if not (empty.seg == 0).all():
      raise RenderError("the camera sees past the table's edge (the table must fill its "
                        "view)")
    self._table_rgb, self._table_depth = empty.rgb, empty.depth
    pb.removeBody(table, physicsClientId=self.client)
    pb.removeBody(floor, physicsClientId=self.client)
    self._pool: dict[Instance, list[int]] = {}
    self._active: set[int] = set()
    self._instance_of: dict[int, Instance] = {}

  def _reset(self) -> None:
    pb.resetSimulation(physicsClientId=self.client)
    forget_client(self.client)
    self._setup()

  def render(self, scene: Scene) -> Observation:
    """Observation of ``scene`` (see ``tsjax.render.render``)."""
    if len(self._pool) > MAX_CACHED_SHAPES:
      self._reset()
    used: dict[Instance, int] = collections.Counter()
    bodies = []
    for obj in scene.objects:
      inst = obj.instance
      pool = self._pool.setdefault(inst, [])
      k = used[inst]
      used[inst] += 1
      if k == len(pool):
        pool.append(build_body(self.client, obj, self.table_z))
        self._active.add(pool[k])
      body = pool[k]
      if body not in self._active:
        _paint(self.client, body, inst, visible=True)
      pos, quat = pose_of(obj, self.table_z)
      pb.resetBasePositionAndOrientation(body, pos, quat, physicsClientId=self.client)
      bodies.append(body)
    now = set(bodies)
    for body in self._active - now:
      _paint(self.client, body, self._instance_of[body], visible=False)
      pb.resetBasePositionAndOrientation(body, self.PARK, (0, 0, 0, 1),
                                         physicsClientId=self.client)
    self._active = now
    for body, obj in zip(bodies, scene.objects):
      self._instance_of[body] = obj.instance
    ids = np.array(bodies, np.int64)
    lut = np.arange(1, len(bodies) + 1, dtype=np.int16)
    obs = capture(self.client, self.size, self._view, self._proj, ids, lut)
    table = (obs.seg < 0) | (obs.depth > self._table_depth)
    rgb = np.where(table[..., None], self._table_rgb, obs.rgb)
    depth = np.where(table, self._table_depth, obs.depth)
    seg = np.where(table, np.int16(0), obs.seg)
    return Observation(rgb, depth, seg)

  def close(self) -> None:
    if self.client is not None and pb.isConnected(self.client):
      forget_client(self.client)
      pb.disconnect(self.client)
    self.client = None

  def __del__(self):
    try:
      self.close()
    except Exception:  # interpreter shutdown
      pass
