"""Perception: an observation (RGB + object masks) -> the PatchScene the search plans on
(paper §V-C): the object-free background, each object's patches pre-rotated to its rotation
bins about its ellipse axis (``tsjax.ellipse``), its pose on the grid. The compact, stackable
form of PatchScenes the closed loop plans on is ``tsjax.planning_state``'s.
"""

from __future__ import annotations

import cv2
import numpy as np

from tsjax import camera
from tsjax.ellipse import axis_rotation, fit_ellipse, mask_center, rotation_bin


def crop_origin(center: tuple[float, float], patch: int) -> tuple[int, int]:
  """Top-left pixel (row, col) of the P×P crop around ``center``: whole pixels, so the
  centre lands within half a pixel of the crop's and an unrotated crop copies pixels
  exactly (``object_patches`` and ``observed_patch`` both cut here)."""
  mid = patch / 2.0
  return int(np.round(center[0] - mid)), int(np.round(center[1] - mid))


class ObservationError(ValueError):
  """An observation that cannot be turned into a PatchScene (shapes, ids, object count)."""


def default_patch_size(size: tuple[int, int]) -> int:
  """The default patch side P for an image of ``size``: 64 at 96×128, scaled with H, even."""
  return max(2, 2 * int(round(32 * size[0] / 96)))


def fill_background(rgb: np.ndarray, objects: np.ndarray, table: np.ndarray | None = None,
                    fill: str = "inpaint", dilate: int = 1) -> np.ndarray:
  """The table with every object removed: object pixels replaced by the table's appearance.

  Args:
    rgb: [H, W_, 3] uint8 image.
    objects: [H, W_] bool union of the object masks.
    table: [H, W_] bool table pixels, used by ``fill="median"`` (all non-object pixels if
      None).
    fill: "inpaint" (cv2 Telea inpainting, keeps shading gradients and textures) or
      "median" (the median table colour everywhere an object was).
    dilate: pixels the object region is grown by first, to also cover anti-aliased edges.

  Returns:
    [H, W_, 3] uint8 background image.
  """
  hole = objects.astype(np.uint8)
  if dilate > 0:
    hole = cv2.dilate(hole, np.ones((2 * dilate + 1,) * 2, np.uint8))
  if not hole.any():
    return rgb.copy()
  if fill == "inpaint":
    return cv2.inpaint(np.ascontiguousarray(rgb), hole, 3, cv2.INPAINT_TELEA)
  if fill == "median":
    keep = ~hole.astype(bool) if table is None else (table & ~hole.astype(bool))
    if not keep.any():
      keep = ~hole.astype(bool)
    colour = np.median(rgb[keep], axis=0) if keep.any() else np.zeros(3)
    out = rgb.copy()
    out[hole.astype(bool)] = np.round(colour).astype(np.uint8)
    return out
  raise ObservationError(f"fill_background: unknown fill {fill!r} (use 'inpaint' or 'median')")


def bin_warp(e, rot_bin: int, num_bins: int, patch: int) -> np.ndarray:
  """[2, 3] the affine map (OpenCV's (col, row) frame, pixel centres at integers) from the
  observed image to the P×P patch of rotation bin ``rot_bin``: the turn about the ellipse
  ``e``'s centre that puts its major axis at ``camera.bin_angle_deg(rot_bin, R)``, then
  the whole-pixel shift to the crop at ``crop_origin(e.center, patch)``. Table angles run
  from +x towards +y; the image maps (x, y) to (-row, -col), a reflection, so a table
  rotation by d is an image rotation by -d in OpenCV's frame, which
  ``cv2.getRotationMatrix2D`` writes as angle +d."""
  # cv2 coordinates put pixel centres at integers; Ellipse centres at k + 0.5.
  cy, cx = e.center[0] - 0.5, e.center[1] - 0.5
  top, left = crop_origin(e.center, patch)
  delta = axis_rotation(e.major_yaw_deg, float(camera.bin_angle_deg(rot_bin, num_bins)))
  m = cv2.getRotationMatrix2D((cx, cy), delta, 1.0)
  m[:, 2] -= (left, top)  # integer: no resampling at 0°
  return m


def source_points(m: np.ndarray, patch: int) -> tuple[np.ndarray, np.ndarray]:
  """(x [P, P], y [P, P]) float64: where the centre of each pixel of the P×P output of the
  affine map ``m`` comes from in the source, in OpenCV's frame (column x, row y, pixel
  centres at integers; unbounded: may lie off the source)."""
  inv = cv2.invertAffineTransform(m)
  rows, cols = np.indices((patch, patch), dtype=np.float64)
  return (inv[0, 0] * cols + inv[0, 1] * rows + inv[0, 2],
          inv[1, 0] * cols + inv[1, 1] * rows + inv[1, 2])


def _warp_nearest(src: np.ndarray, m: np.ndarray, patch: int) -> np.ndarray:
  """``cv2.warpAffine(src, m, (patch, patch))`` with nearest-neighbour sampling that rounds
  to the nearest source pixel (OpenCV's INTER_NEAREST truncates, a half-pixel shift): the
  rounded source points, clipped to one pixel off the image (still outside, and within
  int16), copied by ``cv2.remap`` (zero off the source)."""
  h, w = src.shape[:2]
  x, y = source_points(m, patch)
  xy = np.stack([np.clip(np.rint(x), -1, w), np.clip(np.rint(y), -1, h)], -1)
  return cv2.remap(src, xy.astype(np.int16), None, cv2.INTER_NEAREST,
                   borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def mask_box(mask: np.ndarray) -> tuple[slice, slice] | None:
  """(rows, cols) slices of the bounding box of a [H, W_] bool mask; None if it is empty."""
  rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
  if not rows.size:
    return None
  return slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1)


def _premultiplied(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
  """[H, W_, 4] float32: RGB in [0, 1] times the mask, and the mask; computed only on the
  mask's bounding box (``mask_box``; elsewhere both are 0 anyway)."""
  out = np.zeros(mask.shape + (4,), np.float32)
  box = mask_box(mask)
  if box is not None:
    alpha = mask[box].astype(np.float32)
    out[box + (slice(0, 3),)] = rgb[box].astype(np.float32) / 255.0 * alpha[..., None]
    out[box + (3,)] = alpha
  return out


def object_patches(rgb: np.ndarray, mask: np.ndarray, num_bins: int, patch: int,
                   depth: np.ndarray | None = None):
  """Pre-rotated RGBA patches of one object (paper §V-C, Fig. 4).

  The crop is centred at the mask centroid; in bin r the object is rotated about that
  centroid so that its ellipse major axis lies at ``camera.bin_angle_deg(r, R)`` from the
  table's x axis (``bin_warp``). RGB is warped premultiplied by alpha and divided back, so
  no table colour bleeds into the object's edge. Alpha is the mask warped
  nearest-neighbour: the rotated mask samples the object at pixel centres as the renderer
  does, where a bilinear mask thresholded at one half loses thin parts (a bar 2 px wide
  turned 90° about a centroid between pixels kept half its pixels; a pen could leave no
  footprint at all). The crop is shifted by whole pixels (the centroid lands within half a
  pixel of the patch centre), so a bin that needs no rotation copies the object exactly.

  ``depth``: the axis is the footprint's (``fit_ellipse``).

  Returns:
    (patches [R, P, P, 4] float32 RGBA in [0, 1] (RGB not premultiplied),
     Ellipse of the mask).
  """
  e = fit_ellipse(mask, depth)
  src = _premultiplied(rgb, mask)
  out = np.zeros((num_bins, patch, patch, 4), np.float32)
  for r in range(num_bins):
    m = bin_warp(e, r, num_bins, patch)
    warped = cv2.warpAffine(src, m, (patch, patch), flags=cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    nearest = _warp_nearest(src, m, patch)
    a = np.clip(warped[..., 3], 0.0, 1.0)
    rgb_r = np.where(a[..., None] > 1e-6, warped[..., :3] / np.maximum(a[..., None], 1e-6),
                     nearest[..., :3])
    out[r, ..., :3] = np.clip(rgb_r, 0.0, 1.0)
    out[r, ..., 3] = nearest[..., 3]
  return out, e


def observed_patch(rgb: np.ndarray, mask: np.ndarray, patch: int):
  """One object's RGBA crop as the camera saw it, and where it goes back in the image.

  The crop is the unrotated counterpart of ``object_patches``: the same whole-pixel shift
  puts the mask centroid within half a pixel of the patch centre, so pasting the patch
  with its top-left at ``origin`` reproduces the object's pixels exactly.

  Returns:
    (patch [P, P, 4] float32 RGBA in [0, 1], origin (row, col) int top-left pixel).
  """
  if not mask.any():
    raise ValueError("observed_patch: the mask is empty")
  top, left = crop_origin(mask_center(mask), patch)
  h, w = mask.shape
  out = np.zeros((patch, patch, 4), np.float32)
  r0, r1 = max(top, 0), min(top + patch, h)
  c0, c1 = max(left, 0), min(left + patch, w)
  if r1 > r0 and c1 > c0:
    a = mask[r0:r1, c0:c1].astype(np.float32)
    out[r0 - top:r1 - top, c0 - left:c1 - left, :3] = (
        rgb[r0:r1, c0:c1].astype(np.float32) / 255.0 * a[..., None])
    out[r0 - top:r1 - top, c0 - left:c1 - left, 3] = a
  return out, (top, left)


def observe_masks(rgb, masks, num_objects_max: int | None = None, num_bins: int = 2,
                  patch: int | None = None, grid: tuple[int, int] = camera.DEFAULT_GRID,
                  table=None, fill: str = "inpaint", as_observed: bool = True,
                  depth=None):
  """Observation (image + one boolean mask per object) -> PatchScene (paper §V-C).

  Objects start ``AS_OBSERVED``: the root state's composite is the observation itself,
  so a plan that moves one object leaves the others exactly as they are on the table.
  With ``as_observed=False`` every object starts snapped to its centroid's cell and the
  nearest rotation bin (the published code's state), which draws the untouched objects
  tidier than they are.

  Args:
    rgb: [H, W_, 3] uint8 top-down image.
    masks: [N_obs, H, W_] bool, object i's mask (an empty mask makes a padding slot).
    num_objects_max: N, slots in the scene (defaults to N_obs); must be >= N_obs.
    num_bins: R rotation bins.
    patch: P, patch side in pixels (default ``default_patch_size``: 64 at 96×128).
    grid: (Hg, Wg) placement grid.
    table: optional [H, W_] bool table pixels (for ``fill="median"``).
    fill: how the background is filled where objects were ("inpaint" | "median").
    as_observed: start every object ``AS_OBSERVED`` (else at ``rotation_bin``).
    depth: optional [H, W_] depth (metres from the camera): each object's rotation axis is
      then its footprint's (``fit_ellipse``), else its mask's.

  Returns:
    PatchScene with background [H, W_, 3], patches [N, R, P, P, 4], valid [N], poses
    [N, 3] int32 = (grid cell of the centroid, ``AS_OBSERVED`` or the ``rotation_bin`` of
    the major axis), observed [N, P, P, 4] and origin [N, 2] int32.

  Raises:
    ObservationError: on bad shapes or dtypes, or more objects than ``num_objects_max``.
  """
  import jax.numpy as jnp  # local: perception's ellipse helpers stay importable without jax

  from tsjax.types import AS_OBSERVED, PatchScene

  rgb = np.asarray(rgb)
  masks = np.asarray(masks)
  if rgb.ndim != 3 or rgb.shape[-1] != 3 or rgb.dtype != np.uint8:
    raise ObservationError(f"observe: rgb must be [H, W, 3] uint8, got {rgb.shape} {rgb.dtype}")
  h, w = rgb.shape[:2]
  if masks.ndim != 3 or masks.shape[1:] != (h, w):
    raise ObservationError(f"observe: masks must be [N, {h}, {w}], got {masks.shape}")
  masks = masks.astype(bool)
  if depth is not None:
    depth = np.asarray(depth)
    if depth.shape != (h, w):
      raise ObservationError(f"observe: depth must be [{h}, {w}], got {depth.shape}")
  n_obs = masks.shape[0]
  n = n_obs if num_objects_max is None else int(num_objects_max)
  if n_obs > n:
    extra = [i for i in range(n, n_obs) if masks[i].any()]
    if extra:
      raise ObservationError(f"observe: object {extra[0]} is beyond num_objects_max={n}")
    masks, n_obs = masks[:n], n
  if num_bins < 1:
    raise ObservationError(f"observe: num_bins must be >= 1, got {num_bins}")
  p = default_patch_size((h, w)) if patch is None else int(patch)
  if p < 2:
    raise ObservationError(f"observe: patch must be >= 2 pixels, got {p}")
  hg, wg = grid
  if not (1 <= hg <= h and 1 <= wg <= w):
    raise ObservationError(f"observe: grid {grid} does not fit an image of {(h, w)}")

  background = fill_background(rgb, masks.any(0), table, fill)
  patches = np.zeros((n, num_bins, p, p, 4), np.float32)
  observed = np.zeros((n, p, p, 4), np.float32)
  origin = np.zeros((n, 2), np.int32)
  valid = np.zeros((n,), bool)
  poses = np.zeros((n, 3), np.int32)
  for i in range(n_obs):
    if not masks[i].any():
      continue
    patches[i], e = object_patches(rgb, masks[i], num_bins, p, depth)
    observed[i], origin[i] = observed_patch(rgb, masks[i], p)
    x, y = camera.pixel_to_table(e.center[0], e.center[1], (h, w))
    row, col = camera.table_to_cell(x, y, (h, w), grid)
    rot = AS_OBSERVED if as_observed else rotation_bin(e.major_yaw_deg, num_bins)
    poses[i] = (int(row), int(col), rot)
    valid[i] = True
  return PatchScene(background=jnp.asarray(background.astype(np.float32) / np.float32(255.0)),
                    patches=jnp.asarray(patches), valid=jnp.asarray(valid),
                    poses=jnp.asarray(poses), observed=jnp.asarray(observed),
                    origin=jnp.asarray(origin))


def observe(rgb, seg, num_objects_max: int, num_bins: int = 2, patch: int | None = None,
            grid: tuple[int, int] = camera.DEFAULT_GRID, fill: str = "inpaint",
            as_observed: bool = True, depth=None):
  """Observation (image + segmentation [+ depth]) -> PatchScene; see ``observe_masks``.

  Args:
    rgb: [H, W_, 3] uint8.
    seg: [H, W_] int segmentation: -1 nothing, 0 table, i + 1 object i.
    num_objects_max: N slots; an id above N is an error.

  Raises:
    ObservationError: on bad shapes or an object id beyond ``num_objects_max``.
  """
  from tsjax.types import TABLE_ID

  seg = np.asarray(seg)
  if seg.ndim != 2:
    raise ObservationError(f"observe: seg must be [H, W], got {seg.shape}")
  ids = np.unique(seg)
  too_big = ids[ids > num_objects_max]
  if too_big.size:
    raise ObservationError(
        f"observe: object id {int(too_big[0])} (object {int(too_big[0]) - 1}) exceeds "
        f"num_objects_max={num_objects_max}")
  masks = seg[None] == (np.arange(num_objects_max) + 1)[:, None, None]
  return observe_masks(rgb, masks, num_objects_max, num_bins, patch, grid,
                       table=seg == TABLE_ID, fill=fill, as_observed=as_observed, depth=depth)
