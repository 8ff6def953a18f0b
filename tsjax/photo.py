"""Photographs on disk: an RGB image, its object masks, its depth and its camera, read,
checked and brought into the networks' view (``experiments.render`` writes them through
``tsjax.photo_write``, ``experiments.plan`` reads them; ``tsjax.photo_plan`` records and
draws a plan on one).

A photograph folder holds ``rgb.png`` (8-bit colour), ``masks.png`` (a 16-bit label image:
0 background, k = object k), ``depth.npy`` (float32 metres along the optical axis, H×W) and
``camera.json`` (DESIGN.md, "Camera JSON"). Masks may also be a folder of binary PNGs, one
per object in name order; depth may also be a 16-bit PNG in millimetres.

**Another camera.** The networks learned from one camera (``camera.training_camera`` at
their image size). An image from any other pinhole camera is mapped onto that camera's view
through the table plane z = 0, a homography (``camera.plane_homography``): RGB bilinear,
masks nearest-neighbour, and depth re-projected: each pixel gets the training camera's depth
of the point the photograph's camera sees there, ``HEIGHT - h`` for its height h above the
table (``camera.backproject_heights``), so what perception reads from depth (heights, the
footprints of ``ellipse.to_footprint``) survives the change of camera. The map is exact
on the table top only. A point at height h is displaced by parallax: it lands where the
photograph's ray through it meets the table, which differs from the training camera's view of
it by about h·(tan α - tan α_t) for rays α, α_t off the vertical, so tall objects off the
optical axis lean and their masks and patches shift with their height (1 cm at h = 10 cm
for a 6° difference in the rays); the table plane outside the photograph's view is filled
with the nearest border colour, masks there are empty. Without a camera the image is taken
to frame the table as the training camera does, and is only resized.

Bad input raises ``PhotoError`` (or ``camera.CameraError``) with one line that names the
file and the problem. Nothing here renders or imports a renderer.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import cv2
import numpy as np

from tsjax import camera

RGB_FILE = "rgb.png"
MASKS_FILE = "masks.png"
DEPTH_FILE = "depth.npy"
CAMERA_FILE = "camera.json"


class PhotoError(ValueError):
  """A photograph's file that cannot be used; the message names the file and the problem."""


class Photo(NamedTuple):
  """A photograph: as read (``read_photo``), or in the networks' view, the training camera
  at their image size (``to_view``)."""

  rgb: np.ndarray  # [H, W_, 3] uint8
  masks: np.ndarray  # [N, H, W_] bool, object k's mask (label k + 1, or the k-th file)
  depth: np.ndarray | None  # [H, W_] float32 training camera's z-distance, metres
  camera: camera.Camera | None  # the photograph's camera (None: not given)
  view_from_input: np.ndarray  # [3, 3] homography, input pixels (u, v) -> view pixels
  input_size: tuple[int, int]  # (H_in, W_in) of the file's image
  warped: bool  # the image was mapped (``warp``), not taken as it is
  mask_names: list  # per object: its label (int) or its file name
  files: dict  # role ("rgb", "masks", "depth", "camera") -> path read


# --------------------------------------------------------------------------- reading


def _imread(path, what: str) -> np.ndarray:
  path = os.fspath(path)
  if not os.path.exists(path):
    raise PhotoError(f"{path}: no such file ({what})")
  if os.path.isdir(path):
    raise PhotoError(f"{path}: a folder, not an image file ({what})")
  image = cv2.imread(path, cv2.IMREAD_UNCHANGED)
  if image is None:
    raise PhotoError(f"{path}: not an image OpenCV can read ({what})")
  return image


def read_rgb(path) -> np.ndarray:
  """An 8-bit colour image file -> [H, W, 3] uint8 RGB (an alpha channel is dropped).

  Raises:
    PhotoError: missing or unreadable, grey, or not 8-bit.
  """
  image = _imread(path, "the RGB image")
  if image.ndim != 3 or image.shape[2] not in (3, 4):
    raise PhotoError(f"{path}: a grey image; the RGB image must have 3 colour channels")
  if image.dtype != np.uint8:
    raise PhotoError(f"{path}: {image.dtype} pixels; the RGB image must be 8-bit")
  return np.ascontiguousarray(image[..., 2::-1])


def read_depth(path, size: tuple[int, int]) -> np.ndarray:
  """A depth file -> [H, W] float32 metres along the optical axis: ``.npy`` in metres or a
  16-bit ``.png`` in millimetres. Holes (0, NaN, ±inf) come back as 0 (``load_photo`` takes
  them for the table).

  Raises:
    PhotoError: missing or unreadable, not H×W (``size``), or negative values.
  """
  path = os.fspath(path)
  if path.lower().endswith(".npy"):
    if not os.path.isfile(path):
      raise PhotoError(f"{path}: no such file (the depth)")
    try:
      depth = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as e:
      raise PhotoError(f"{path}: not a NumPy array file ({e})") from None
    if depth.dtype.kind not in "fiu":
      raise PhotoError(f"{path}: {depth.dtype} values; depth must be numbers (metres)")
    depth = depth.astype(np.float32)
  else:
    image = _imread(path, "the depth")
    if image.ndim != 2 or image.dtype != np.uint16:
      raise PhotoError(f"{path}: depth images must be 16-bit single-channel PNGs in "
                       f"millimetres (or .npy in metres)")
    depth = image.astype(np.float32) / 1000.0
  if depth.shape != tuple(size):
    raise PhotoError(f"{path}: depth of shape {depth.shape}, but the image is "
                     f"{size[0]}×{size[1]}")
  depth = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
  if (depth < 0).any():
    raise PhotoError(f"{path}: negative depth ({float(depth.min()):.3g} m)")
  return depth


def _check_count(n: int, max_objects: int, path) -> None:
  if n > max_objects:
    raise PhotoError(f"{path}: {n} objects, more than the maximum of {max_objects}")


def _label_masks(path, size, max_objects) -> tuple[np.ndarray, list]:
  image = _imread(path, "the masks")
  if image.ndim != 2 or image.dtype not in (np.uint8, np.uint16):
    raise PhotoError(f"{path}: masks must be an 8- or 16-bit single-channel label image "
                     f"(0 background, k = object k) or a folder of binary PNGs")
  if image.shape != tuple(size):
    raise PhotoError(f"{path}: masks of size {image.shape[0]}×{image.shape[1]}, but the "
                     f"image is {size[0]}×{size[1]}")
  k = int(image.max())
  if k == 0:
    raise PhotoError(f"{path}: no objects (every label is 0, the background)")
  _check_count(k, max_objects, path)
  present = np.zeros(k + 1, bool)
  present[np.unique(image)] = True
  missing = [j for j in range(1, k + 1) if not present[j]]
  if missing:
    raise PhotoError(f"{path}: the mask of object {missing[0]} is empty (labels must be "
                     f"1..{k} with no gap)")
  return image[None] == np.arange(1, k + 1)[:, None, None], list(range(1, k + 1))


def _folder_masks(path, size, max_objects) -> tuple[np.ndarray, list]:
  names = sorted(f for f in os.listdir(path) if f.lower().endswith(".png"))
  if not names:
    raise PhotoError(f"{path}: a masks folder with no PNG files")
  _check_count(len(names), max_objects, path)
  masks = []
  for name in names:
    file = os.path.join(path, name)
    image = _imread(file, "a mask")
    if image.shape[:2] != tuple(size):
      raise PhotoError(f"{file}: a mask of size {image.shape[0]}×{image.shape[1]}, but the "
                       f"image is {size[0]}×{size[1]}")
    mask = image.reshape(image.shape[:2] + (-1,)).any(axis=2)
    if not mask.any():
      raise PhotoError(f"{file}: the mask is empty")
    for j, other in enumerate(masks):
      both = int((mask & other).sum())
      if both:
        raise PhotoError(f"{file}: overlaps {os.path.join(path, names[j])} in {both} "
                         f"pixels (each pixel belongs to one object at most)")
    masks.append(mask)
  return np.stack(masks), names


def read_masks(path, size: tuple[int, int], max_objects: int) -> tuple[np.ndarray, list]:
  """Object masks from a label image or a folder of binary PNGs (one per object, in name
  order; any non-zero pixel is the object's).

  Returns:
    (masks [N, H, W] bool, names: per object its label or its file name).

  Raises:
    PhotoError: missing or unreadable, another size than the image (``size``), an empty
      mask (a label missing from 1..K), overlapping masks, or more than ``max_objects``.
  """
  path = os.fspath(path)
  if os.path.isdir(path):
    return _folder_masks(path, size, max_objects)
  return _label_masks(path, size, max_objects)


# --------------------------------------------------------------------------- warping


def _sample_nearest(src: np.ndarray, map_u: np.ndarray, map_v: np.ndarray, fill):
  """src sampled at the nearest pixel of (map_u, map_v) (OpenCV pixels; rounded, not
  truncated), ``fill`` outside."""
  seen = np.isfinite(map_u) & np.isfinite(map_v)
  u = np.rint(np.where(seen, map_u, -1.0)).astype(np.int64)
  v = np.rint(np.where(seen, map_v, -1.0)).astype(np.int64)
  h, w = src.shape[:2]
  inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
  out = np.full(map_u.shape + src.shape[2:], fill, src.dtype)
  out[inside] = src[v[inside], u[inside]]
  return out


def warp(rgb: np.ndarray, masks: np.ndarray, depth: np.ndarray | None, src: camera.Camera,
         dst: camera.Camera):
  """An image of camera ``src`` mapped onto camera ``dst``'s view of the table plane.

  Each ``dst`` pixel (u, v) samples ``src`` at H⁻¹ (u, v, 1), H = ``plane_homography(src,
  dst)``: RGB bilinear (the nearest border colour outside ``src``'s view), masks nearest;
  depth becomes ``dst``'s z-distance to a point at the height above the table that ``src``
  sees there (``dst`` looking straight down: HEIGHT - h), holes and outside at the table.

  Args:
    rgb: [H_s, W_s, 3] uint8; masks: [N, H_s, W_s] bool; depth: [H_s, W_s] or None.
    src, dst: the cameras (``src.size`` must be the images').

  Returns:
    (rgb [H, W, 3] uint8, masks [N, H, W] bool, depth [H, W] float32 or None) at
    ``dst.size``.
  """
  h, w = dst.size
  inv = np.linalg.inv(camera.plane_homography(src, dst))
  v, u = np.indices((h, w), dtype=np.float64)
  q = inv @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
  ahead = q[2] > 1e-12  # the plane point is in front of src
  with np.errstate(divide="ignore", invalid="ignore"):
    map_u = np.where(ahead, q[0] / q[2], np.nan).reshape(h, w)
    map_v = np.where(ahead, q[1] / q[2], np.nan).reshape(h, w)
  outside = -1e6  # a source pixel far off the image: the border colour
  out_rgb = cv2.remap(np.ascontiguousarray(rgb),
                      np.where(np.isfinite(map_u), map_u, outside).astype(np.float32),
                      np.where(np.isfinite(map_v), map_v, outside).astype(np.float32),
                      cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
  out_masks = np.zeros((len(masks), h, w), bool)
  for k, m in enumerate(masks):
    out_masks[k] = _sample_nearest(m, map_u, map_v, False)
  out_depth = None
  if depth is not None:
    height = camera.backproject_heights(src, depth)
    height = np.where(np.asarray(depth) > 0, height, 0.0)  # holes: the table
    height = np.clip(height, 0.0, camera.HEIGHT - camera.NEAR)
    seen = _sample_nearest(height.astype(np.float32), map_u, map_v, np.float32(0.0))
    top = float(dst.world_from_camera[2, 3])
    out_depth = (top - seen).astype(np.float32)
  return out_rgb, out_masks, out_depth


# --------------------------------------------------------------------------- a photograph


def beside(rgb_path, name: str) -> str | None:
  """``name`` in the folder of ``rgb_path`` if that file exists (a photograph folder)."""
  path = os.path.join(os.path.dirname(os.fspath(rgb_path)), name)
  return path if os.path.exists(path) else None


def read_photo(rgb_path, masks_path=None, depth_path=None, camera_path=None,
               max_objects: int = 12) -> Photo:
  """Read and check a photograph's files, as they are (``view_from_input`` the identity).

  The masks, the depth and the camera default to ``masks.png``, ``depth.npy`` and
  ``camera.json`` beside the RGB image (masks are required, depth and camera optional).
  Without a camera the image must frame the table as the training camera does (H:W = 3:4).

  Raises:
    PhotoError, camera.CameraError: any bad file (one line naming it).
  """
  files = {"rgb": os.fspath(rgb_path)}
  rgb = read_rgb(rgb_path)
  in_size = rgb.shape[:2]
  masks_path = masks_path or beside(rgb_path, MASKS_FILE)
  if masks_path is None:
    raise PhotoError(f"{rgb_path}: no masks (give --masks, or put {MASKS_FILE} beside the "
                     f"image); tsjax does not segment images")
  files["masks"] = os.fspath(masks_path)
  masks, names = read_masks(masks_path, in_size, max_objects)
  depth_path = depth_path or beside(rgb_path, DEPTH_FILE)
  depth = None
  if depth_path is not None:
    files["depth"] = os.fspath(depth_path)
    depth = read_depth(depth_path, in_size)
  camera_path = camera_path or beside(rgb_path, CAMERA_FILE)
  cam = None
  if camera_path is not None:
    files["camera"] = os.fspath(camera_path)
    cam = camera.load_camera(camera_path)
    if cam.size != in_size:
      raise PhotoError(f"{camera_path}: a camera of {cam.height}×{cam.width} pixels, but "
                       f"{rgb_path} is {in_size[0]}×{in_size[1]}")
  elif 4 * in_size[0] != 3 * in_size[1]:
    raise PhotoError(f"{rgb_path}: {in_size[0]}×{in_size[1]} is not H:W = 3:4; without "
                     f"a camera (--camera) the image must frame the table as the "
                     f"training camera does")
  return Photo(rgb, masks, depth, cam, np.eye(3), in_size, False, names, files)


def to_view(shot: Photo, size: tuple[int, int] = camera.DEFAULT_SIZE) -> Photo:
  """A photograph as read (``read_photo``) in the networks' view at ``size`` = (H, W):
  warped onto ``camera.training_camera(size)`` (``warp``) unless it is that camera already,
  resized when it has no camera. Depth holes become the table.

  Raises:
    PhotoError: an object that falls outside the view (naming the masks' file).
  """
  view = camera.training_camera(size)
  src = shot.camera or camera.training_camera(shot.input_size)
  rgb, masks, depth = shot.rgb, shot.masks, shot.depth
  homography = camera.plane_homography(src, view)
  warped = not (shot.input_size == tuple(size)
                and np.allclose(homography, np.eye(3), atol=1e-9))
  if not warped:
    homography = np.eye(3)
    if depth is not None:
      depth = np.where(depth > 0, depth, np.float32(view.world_from_camera[2, 3]))
  else:
    rgb, masks, depth = warp(rgb, masks, depth, src, view)
    gone = [k for k in range(len(masks)) if not masks[k].any()]
    if gone:
      raise PhotoError(f"{shot.files['masks']}: object {shot.mask_names[gone[0]]} lies "
                       f"outside the networks' view of the table")
  return shot._replace(rgb=rgb, masks=masks, depth=depth, view_from_input=homography,
                       warped=warped)


def load_photo(rgb_path, masks_path=None, depth_path=None, camera_path=None,
               size: tuple[int, int] = camera.DEFAULT_SIZE, max_objects: int = 12) -> Photo:
  """``read_photo`` then ``to_view``: a photograph's files in the networks' view."""
  return to_view(read_photo(rgb_path, masks_path, depth_path, camera_path, max_objects), size)


def to_input_pixels(photo: Photo, rows, cols) -> np.ndarray:
  """Continuous view pixels (row, col) -> OpenCV pixels [..., 2] = (u, v) of the input
  image (through the table plane)."""
  inv = np.linalg.inv(photo.view_from_input)
  pts = np.stack([np.asarray(cols, float) - 0.5, np.asarray(rows, float) - 0.5,
                  np.ones(np.shape(rows))], axis=-1)
  q = pts @ inv.T
  return q[..., :2] / q[..., 2:3]
