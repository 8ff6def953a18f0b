"""The one camera model of tsjax: a fixed pinhole camera looking straight down at the table.

Table frame: x, y on the table surface (metres, origin at the table centre), z up from the
surface. "Front" is -x (the robot's and viewer's side), "left" is +y. The image is what a
person at the front sees from above: row 0 is the far edge (+x), column 0 is the left (+y).

Every module converts table metres <-> pixels <-> grid cells through these functions and
never re-derives them. ``Camera`` describes any other pinhole camera (the camera JSON of
``experiments.render`` and ``experiments.plan``); ``training_camera`` is this one as a
``Camera``, and ``plane_homography`` maps one camera's view of the table plane onto another's. Because the image plane is parallel to the table, the map from the
table plane (z = 0) to pixels is affine; points above the table project further out by the
factor ``HEIGHT / (HEIGHT - z)`` (see ``project``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

HEIGHT = 1.2  # camera centre above the table surface, metres
VIEW_X = 0.35  # half extent of the view along table x at z = 0 (rows), metres
VIEW_Y = VIEW_X * 4.0 / 3.0  # half extent along table y (columns), metres; 3:4 aspect
TABLE_X = (-0.3, 0.3)  # default table (workspace) extent, metres
TABLE_Y = (-0.4, 0.4)
DEFAULT_SIZE = (96, 128)  # (H, W) pixels; the paper preset uses (360, 480)
DEFAULT_GRID = (12, 16)  # (Hg, Wg) placement grid rows and columns
NEAR, FAR = 0.05, 3.0  # clipping planes for the renderers, metres


class Intrinsics(NamedTuple):
  height: int  # H pixels
  width: int  # W pixels
  fy: float  # focal length in pixels along rows
  fx: float  # focal length in pixels along columns
  fovy_deg: float  # vertical field of view, degrees (rows span table x)


def intrinsics(size: tuple[int, int] = DEFAULT_SIZE) -> Intrinsics:
  """Pinhole intrinsics for an image of ``size`` = (H, W) that frames the view extents."""
  h, w = size
  fy = (h / 2.0) * HEIGHT / VIEW_X
  fx = (w / 2.0) * HEIGHT / VIEW_Y
  fovy = 2.0 * math.degrees(math.atan(VIEW_X / HEIGHT))
  return Intrinsics(h, w, fy, fx, fovy)


def table_to_pixel(x, y, size: tuple[int, int] = DEFAULT_SIZE):
  """Table-plane metres (z = 0) -> continuous pixel (row, col); pixel centres at k + 0.5."""
  h, w = size
  row = (VIEW_X - np.asarray(x)) / (2 * VIEW_X) * h
  col = (VIEW_Y - np.asarray(y)) / (2 * VIEW_Y) * w
  return row, col


def pixel_to_table(row, col, size: tuple[int, int] = DEFAULT_SIZE):
  """Continuous pixel (row, col) -> table-plane metres (x, y); inverse of table_to_pixel."""
  h, w = size
  x = VIEW_X - np.asarray(row) / h * (2 * VIEW_X)
  y = VIEW_Y - np.asarray(col) / w * (2 * VIEW_Y)
  return x, y


def project(x, y, z, size: tuple[int, int] = DEFAULT_SIZE):
  """A 3-D point in the table frame -> continuous pixel (row, col) through the pinhole."""
  s = HEIGHT / (HEIGHT - np.asarray(z))
  return table_to_pixel(np.asarray(x) * s, np.asarray(y) * s, size)


def pixel_to_table_at_height(row, col, z, size: tuple[int, int] = DEFAULT_SIZE):
  """Continuous pixel (row, col) of a point at height ``z`` -> its table (x, y): the
  inverse of ``project`` for a known height."""
  x0, y0 = pixel_to_table(row, col, size)
  s = (HEIGHT - np.asarray(z)) / HEIGHT
  return x0 * s, y0 * s


def metres_per_pixel(size: tuple[int, int] = DEFAULT_SIZE) -> tuple[float, float]:
  """(metres per row, metres per column) on the table plane."""
  h, w = size
  return 2 * VIEW_X / h, 2 * VIEW_Y / w


def cell_center_pixel(row, col, size: tuple[int, int] = DEFAULT_SIZE,
                      grid: tuple[int, int] = DEFAULT_GRID):
  """Grid cell (row, col) -> its centre as a continuous pixel (row, col)."""
  h, w = size
  hg, wg = grid
  return (np.asarray(row) + 0.5) * h / hg, (np.asarray(col) + 0.5) * w / wg


def cell_to_table(row, col, size: tuple[int, int] = DEFAULT_SIZE,
                  grid: tuple[int, int] = DEFAULT_GRID):
  """Grid cell -> table metres (x, y) of its centre."""
  return pixel_to_table(*cell_center_pixel(row, col, size, grid), size)


def table_to_cell(x, y, size: tuple[int, int] = DEFAULT_SIZE,
                  grid: tuple[int, int] = DEFAULT_GRID):
  """Table metres -> the grid cell (row, col) that contains the point, clipped to the grid."""
  h, w = size
  hg, wg = grid
  r, c = table_to_pixel(x, y, size)
  gr = np.clip(np.floor(np.asarray(r) * hg / h), 0, hg - 1).astype(np.int32)
  gc = np.clip(np.floor(np.asarray(c) * wg / w), 0, wg - 1).astype(np.int32)
  return gr, gc


def image_angle_to_yaw(theta_img_deg):
  """Angle of a direction in the image (degrees, from the +column axis towards +row, as
  OpenCV's ellipse angles are measured) -> the same direction's angle in the table frame
  (degrees from +x towards +y).

  +col is -y and +row is -x, so the image direction (dc, dr) = (cos t, sin t) is the table
  direction (dx, dy) = (-sin t, -cos t), whose angle is atan2(-cos t, -sin t) = -90 - t.
  """
  return (-90.0 - np.asarray(theta_img_deg) + 180.0) % 360.0 - 180.0


def bin_angle_deg(rot_bin, num_bins: int):
  """Rotation bin -> angle of the object's major axis from the table's x axis, degrees.

  Bins split the 180 degrees an ellipse axis can take: bin 0 aligns the major axis with x,
  and with R = 2 bin 1 aligns it with y (the published code's phi and phi + 90).
  """
  return np.asarray(rot_bin) * 180.0 / num_bins


def eye_target_up():
  """Camera pose in the table frame for the renderers: eye, look-at target and up vector.

  Up is +x so that image row 0 is the far edge; the image's right is then -y.
  """
  return (0.0, 0.0, HEIGHT), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)


# --- Any pinhole camera: the camera JSON (DESIGN.md, "Camera JSON") -----------------------
#
# Pixel coordinates (u, v) here are OpenCV's: u along columns, v along rows, pixel centres at
# integers, so the continuous (row, col) of the functions above is (v + 0.5, u + 0.5).

CAMERA_KEYS = ("width", "height", "fx", "fy", "cx", "cy", "world_from_camera")
POSE_TOLERANCE = 1e-4  # how far world_from_camera's 3×3 block may be from a rotation
# The OpenCV camera frame (x right, y down, z forward) of the fixed camera in the table frame:
# image right is -y, image down is -x, forward is -z.
TRAINING_ROTATION = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


class CameraError(ValueError):
  """A camera description that cannot be used; the message names the file or the field."""


class Camera(NamedTuple):
  """A pinhole camera looking at the table: the camera JSON's fields."""

  width: int  # W pixels
  height: int  # H pixels
  fx: float  # focal length along columns, pixels
  fy: float  # focal length along rows, pixels
  cx: float  # principal point's column, OpenCV pixels (centres at integers)
  cy: float  # principal point's row, OpenCV pixels
  world_from_camera: np.ndarray  # [4, 4] float64 table frame <- OpenCV camera frame, metres

  @property
  def size(self) -> tuple[int, int]:
    """(H, W) of the image."""
    return self.height, self.width

  @property
  def matrix(self) -> np.ndarray:
    """[3, 3] K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]."""
    return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def training_camera(size: tuple[int, int] = DEFAULT_SIZE) -> Camera:
  """THE camera of this module as a ``Camera``: straight down from ``HEIGHT``, principal point
  at the image centre, so ``project_points`` agrees with ``table_to_pixel``."""
  k = intrinsics(size)
  pose = np.eye(4)
  pose[:3, :3] = TRAINING_ROTATION
  pose[2, 3] = HEIGHT
  return Camera(k.width, k.height, k.fx, k.fy, k.width / 2.0 - 0.5, k.height / 2.0 - 0.5, pose)


def _rotation(axis, degrees: float) -> np.ndarray:
  """[3, 3] rotation by ``degrees`` about the unit ``axis`` (Rodrigues)."""
  a = np.asarray(axis, np.float64) / np.linalg.norm(axis)
  t = math.radians(degrees)
  skew = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
  return np.eye(3) + math.sin(t) * skew + (1.0 - math.cos(t)) * skew @ skew


def moved(cam: Camera, shift=(0.0, 0.0, 0.0), roll_deg: float = 0.0, scale: float = 1.0
          ) -> Camera:
  """``cam`` moved by ``shift`` (metres, table frame), turned by ``roll_deg`` about its own
  optical axis (z), and with ``scale`` times its pixels (the same field of view)."""
  pose = np.array(cam.world_from_camera, np.float64)
  pose[:3, :3] = pose[:3, :3] @ _rotation((0.0, 0.0, 1.0), roll_deg)
  pose[:3, 3] += np.asarray(shift, np.float64)
  s = float(scale)
  return Camera(int(round(cam.width * s)), int(round(cam.height * s)), cam.fx * s, cam.fy * s,
                (cam.cx + 0.5) * s - 0.5, (cam.cy + 0.5) * s - 0.5, pose)


def project_points(cam: Camera, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """Table-frame points [..., 3] -> (u, v, depth) through ``cam``: OpenCV pixels and the
  z-distance along the optical axis, u = fx·X/Z + cx, v = fy·Y/Z + cy for the camera-frame
  point (X, Y, Z) = world_from_camera⁻¹ · p."""
  p = np.asarray(points, np.float64)
  rot, t = cam.world_from_camera[:3, :3], cam.world_from_camera[:3, 3]
  q = (p - t) @ rot  # rotᵀ (p - t), row-wise
  z = q[..., 2]
  return cam.fx * q[..., 0] / z + cam.cx, cam.fy * q[..., 1] / z + cam.cy, z


def table_homography(cam: Camera) -> np.ndarray:
  """[3, 3] H taking the table plane's (x, y, 1) to ``cam``'s homogeneous (u, v, 1):
  H = K · [r₁ r₂ t] of camera_from_world (the plane z = 0 drops r₃)."""
  inv = np.linalg.inv(cam.world_from_camera)
  return cam.matrix @ inv[:3][:, [0, 1, 3]]


def plane_homography(src: Camera, dst: Camera) -> np.ndarray:
  """[3, 3] map of ``src`` pixels to ``dst`` pixels through the table plane z = 0:
  H_dst · H_src⁻¹, normalised so H[2, 2] = 1. Exact for points on the table; a point at
  height z is displaced by parallax unless the two cameras share their centre."""
  h = table_homography(dst) @ np.linalg.inv(table_homography(src))
  return h / h[2, 2]


def backproject_heights(cam: Camera, depth: np.ndarray) -> np.ndarray:
  """[H, W] heights above the table (metres) of the points a depth image [H, W] (z-distance
  along the optical axis) of ``cam`` sees: p = world_from_camera · (d·K⁻¹ (u, v, 1))."""
  v, u = np.indices(depth.shape, dtype=np.float64)
  d = np.asarray(depth, np.float64)
  x = (u - cam.cx) / cam.fx * d
  y = (v - cam.cy) / cam.fy * d
  rot, t = cam.world_from_camera[:3, :3], cam.world_from_camera[:3, 3]
  return rot[2, 0] * x + rot[2, 1] * y + rot[2, 2] * d + t[2]


def camera_to_dict(cam: Camera) -> dict:
  """The camera JSON object of ``cam``."""
  return {"width": int(cam.width), "height": int(cam.height), "fx": float(cam.fx),
          "fy": float(cam.fy), "cx": float(cam.cx), "cy": float(cam.cy),
          "world_from_camera": np.asarray(cam.world_from_camera, float).tolist()}


def _number(value, key: str) -> float:
  if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
    raise CameraError(f"{key!r} must be a finite number, got {value!r}")
  return float(value)


def camera_from_dict(data) -> Camera:
  """A ``Camera`` from a parsed camera JSON object, checked.

  Raises:
    CameraError: not an object, a key missing or unknown, a size that is not a positive
      integer, a focal length that is not positive, a pose that is not 4×4, singular, not a
      rigid motion, or one that does not look down at the table.
  """
  if not isinstance(data, dict):
    raise CameraError(f"a camera must be a JSON object, got {type(data).__name__}")
  for key in CAMERA_KEYS:
    if key not in data:
      raise CameraError(f"missing key {key!r}")
  extra = sorted(set(data) - set(CAMERA_KEYS))
  if extra:
    raise CameraError(f"unknown key {extra[0]!r} (allowed: {', '.join(CAMERA_KEYS)})")
  for key in ("width", "height"):
    if isinstance(data[key], bool) or not isinstance(data[key], int) or data[key] < 1:
      raise CameraError(f"{key!r} must be a positive integer, got {data[key]!r}")
  fx, fy = _number(data["fx"], "fx"), _number(data["fy"], "fy")
  if fx <= 0 or fy <= 0:
    raise CameraError(f"focal lengths must be positive, got fx={fx:g}, fy={fy:g}")
  cx, cy = _number(data["cx"], "cx"), _number(data["cy"], "cy")
  rows = data["world_from_camera"]
  if (not isinstance(rows, list) or len(rows) != 4
      or not all(isinstance(r, list) and len(r) == 4 for r in rows)):
    raise CameraError("'world_from_camera' must be a 4×4 list of rows")
  pose = np.array([[_number(v, "world_from_camera") for v in r] for r in rows])
  det = float(np.linalg.det(pose[:3, :3]))
  if abs(det) < 1e-6:
    raise CameraError(f"'world_from_camera' is singular (det of its rotation {det:.3g})")
  if (not np.allclose(pose[3], (0.0, 0.0, 0.0, 1.0), atol=POSE_TOLERANCE)
      or not np.allclose(pose[:3, :3].T @ pose[:3, :3], np.eye(3), atol=POSE_TOLERANCE)
      or det < 0):
    raise CameraError("'world_from_camera' is not a rigid motion (its 3×3 block must be a "
                      "rotation, its last row 0 0 0 1)")
  cam = Camera(data["width"], data["height"], fx, fy, cx, cy, pose)
  if pose[2, 3] <= 0 or pose[2, 2] >= 0:
    raise CameraError(f"the camera must be above the table looking down (centre at z = "
                      f"{pose[2, 3]:.3f} m, optical axis z = {pose[2, 2]:.3f})")
  return cam


def load_camera(path) -> Camera:
  """Read and check a camera JSON file.

  Raises:
    CameraError: unreadable file, invalid JSON or a bad camera; the message starts with the
      file name.
  """
  import json  # local: the camera model's core needs no JSON

  try:
    with open(path, encoding="utf-8") as f:
      data = json.load(f)
  except OSError as e:
    raise CameraError(f"{path}: cannot read the camera ({e.strerror})") from None
  except UnicodeDecodeError:
    raise CameraError(f"{path}: not a text file (a camera is JSON)") from None
  except json.JSONDecodeError as e:
    raise CameraError(f"{path}: not valid JSON (line {e.lineno} column {e.colno}: {e.msg})"
                      ) from None
  try:
    return camera_from_dict(data)
  except CameraError as e:
    raise CameraError(f"{path}: {e}") from None


def save_camera(cam: Camera, path) -> None:
  """Write ``cam`` as camera JSON atomically (``path.tmp`` then ``os.replace``)."""
  import json
  import os

  d = camera_to_dict(cam)
  lines = [f' "{k}": {json.dumps(d[k])},' for k in CAMERA_KEYS[:-1]]
  rows = ",\n  ".join(json.dumps(r) for r in d["world_from_camera"])
  text = "{\n" + "\n".join(lines) + f'\n "world_from_camera": [\n  {rows}\n ]\n}}\n'
  tmp = f"{path}.tmp"
  with open(tmp, "w", encoding="utf-8") as f:
    f.write(text)
  os.replace(tmp, path)
