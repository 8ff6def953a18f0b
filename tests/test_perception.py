"""tsjax.perception: observations -> PatchScenes."""

import numpy as np
import pytest

from tests.test_ellipse import _rect_mask
from tsjax import ellipse, perception


def test_thin_objects_survive_the_patch_rotation():
  """A pen 2 px wide along the rows, turned 90° about its centroid (which lies between two
  pixel columns): bilinear sampling gives its pixels alpha 1/2, and a footprint
  thresholded at 1/2 kept 28 of its 58 pixels. The nearest-neighbour mask keeps them."""
  m = np.zeros((96, 128), bool)
  m[34:63, 60:62] = True  # 29 rows × 2 columns
  rgb = np.full((96, 128, 3), 200, np.uint8)
  patches, e = perception.object_patches(rgb, m, 2, 64)
  assert e.major_yaw_deg == pytest.approx(0.0, abs=1.0)
  assert (patches[0, ..., 3] > 0.5).sum() == m.sum()  # bin 0: no rotation, an exact copy
  assert (patches[1, ..., 3] > 0.5).sum() >= 0.9 * m.sum()


# --- observe: observation -> PatchScene ---------------------------------------------------


def _observation(objects, size=(96, 128), table=(150, 120, 90)):
  """rgb, seg with each (center_rc, length, width, yaw, colour) drawn as a rectangle."""
  rgb = np.zeros(size + (3,), np.uint8)
  rgb[:] = table
  seg = np.zeros(size, np.int16)
  for i, (center, length, width, yaw, colour) in enumerate(objects):
    m = _rect_mask(center, length, width, yaw, size)
    rgb[m] = colour
    seg[m] = i + 1
  return rgb, seg


def test_observe_poses_patches_and_background():
  import jax

  from tsjax import dynamics
  from tsjax import camera

  # Object 0 centred on cell (4, 6)'s centre (36, 52) (cv2 box centre 35.5, 51.5), long
  # side along table x (yaw 0);
  # object 1 at yaw 60 (nearest bin of R = 2: 90 -> bin 1), centre in cell (9, 12).
  objects = [((35.5, 51.5), 30, 8, 0.0, (200, 30, 30)), ((76.3, 99.6), 24, 8, 60.0, (30, 200, 30))]
  rgb, seg = _observation(objects)
  scene = perception.observe(rgb, seg, num_objects_max=4, num_bins=2, patch=48,
                             as_observed=False)
  assert scene.patches.shape == (4, 2, 48, 48, 4)
  np.testing.assert_array_equal(np.asarray(scene.valid), [True, True, False, False])
  np.testing.assert_array_equal(np.asarray(scene.poses[:2]), [[4, 6, 0], [9, 12, 1]])
  # The background is the table everywhere (uniform table: exact up to inpaint rounding).
  np.testing.assert_allclose(np.asarray(scene.background), np.broadcast_to(
      np.array([150, 120, 90]) / 255.0, rgb.shape), atol=4 / 255)
  # In bin r the major axis lies at bin_angle_deg(r) from the table's x axis.
  for obj in range(2):
    for r in range(2):
      e = ellipse.fit_ellipse(np.asarray(scene.patches[obj, r, ..., 3]) > 0.5)
      diff = (e.major_yaw_deg - camera.bin_angle_deg(r, 2) + 90) % 180 - 90
      assert abs(diff) < 3.0, (obj, r, e.major_yaw_deg)
  # At its own pose, object 0 (on a cell centre, at a bin angle) is reproduced in place.
  draw = jax.jit(lambda s, v: (dynamics.composite(s, s.poses)[0],
                               dynamics.occupancy(s, s.poses, v)))
  img, mask = draw(scene, np.ones(4, bool))
  only0 = np.asarray(draw(scene, np.array([1, 0, 0, 0], bool))[1])
  true0 = seg == 1
  iou = (only0 & true0).sum() / (only0 | true0).sum()
  assert iou > 0.9
  np.testing.assert_allclose(np.asarray(img)[true0 & only0].mean(0), np.array([200, 30, 30]) / 255,
                             atol=0.03)
  # Object 1 is snapped to its cell centre and bin: same area, rotated to the y axis.
  only1 = np.asarray(draw(scene, np.array([0, 1, 0, 0], bool))[1])
  assert abs(only1.sum() - (seg == 2).sum()) < 0.15 * (seg == 2).sum()
  e1 = ellipse.fit_ellipse(only1)
  assert abs((e1.major_yaw_deg - 90 + 90) % 180 - 90) < 3.0
  assert mask.sum() == (only0 | only1).sum()


@pytest.mark.parametrize("patch", [48, 64])
def test_as_observed_root_reproduces_the_observation(patch):
  """Objects start AS_OBSERVED: the root's composite is the observed image on every object
  pixel (any angle, an object cut by the image's edge too), its occupancy is the union of
  the masks, and only the moved object changes when one moves."""
  import jax

  from tsjax import dynamics
  from tsjax.types import AS_OBSERVED

  objects = [((35.5, 51.5), 30, 8, 17.0, (200, 30, 30)), ((76.3, 99.6), 24, 8, 60.0, (30, 200, 30)),
             ((3.0, 120.0), 20, 12, 130.0, (20, 20, 220))]
  rgb, seg = _observation(objects)
  scene = perception.observe(rgb, seg, num_objects_max=4, num_bins=2, patch=patch)
  np.testing.assert_array_equal(np.asarray(scene.poses[:3, 2]), [AS_OBSERVED] * 3)
  assert scene.observed.shape == (4, patch, patch, 4) and scene.origin.shape == (4, 2)
  draw = jax.jit(lambda s, q: (dynamics.composite(s, q)[0], dynamics.occupancy(s, q)))
  img, occ = draw(scene, scene.poses)
  on = seg > 0
  np.testing.assert_allclose(np.asarray(img)[on], rgb[on] / 255.0, atol=1e-6)
  np.testing.assert_array_equal(np.asarray(occ), on)
  moved = dynamics.apply(scene, scene.poses, np.array([0, 2, 3, 0]))
  img2, occ2 = draw(scene, moved)
  keep = (seg == 2) | (seg == 3)
  np.testing.assert_allclose(np.asarray(img2)[keep], rgb[keep] / 255.0, atol=1e-6)
  assert not np.asarray(occ2)[seg == 1].all()  # object 0 left its observed place


# Two axis-aligned rectangles with even sides, centred on cell centres of the default grid
# (cells of 8 × 8 px at 96 × 128): (rows, cols, colour) of each, their centroid's cell, and the
# bin of their long side (rows: table x, yaw 0, bin 0; columns: table y, yaw 90, bin 1).
BOXES = ((slice(18, 38), slice(40, 48), (200, 30, 30)),  # 20 × 8, centroid (28, 44)
         (slice(65, 71), slice(80, 104), (30, 200, 30)))  # 6 × 24, centroid (68, 92)
BOX_CELLS, BOX_BINS = ((3, 5), (8, 11)), (0, 1)


def _box_patch(rows: slice, cols: slice, colour, patch: int = 32) -> np.ndarray:
  """[P, P, 4] RGBA of a box drawn at (rows, cols) of a P × P patch."""
  out = np.zeros((patch, patch, 4), np.float32)
  out[rows, cols, :3] = np.array(colour, np.float32) / 255.0
  out[rows, cols, 3] = 1.0
  return out


@pytest.mark.parametrize("entry", ["observe", "observe_masks"])
@pytest.mark.parametrize("as_observed", [True, False])
def test_observe_known_scene(entry, as_observed):
  """Each entry point on a scene whose answer follows from its construction. A box of even
  sides has its centroid on a pixel corner, so the P = 32 crop starts P/2 above and left
  of it (box 0: (28, 44) - 16 = (12, 28)), holds the box exactly, and turning it by 90°
  about that corner maps pixels onto pixels: the other bin is the box transposed about the
  patch centre. Box 0 lies along its bin-0 axis, box 1 along its bin-1 axis; the third
  slot is padding."""
  from tsjax.types import AS_OBSERVED

  size, table = (96, 128), (150, 120, 90)
  rgb = np.zeros(size + (3,), np.uint8)
  rgb[:] = table
  seg = np.zeros(size, np.int16)
  masks = np.zeros((3,) + size, bool)
  for i, (rows, cols, colour) in enumerate(BOXES):
    rgb[rows, cols] = colour
    seg[rows, cols] = i + 1
    masks[i, rows, cols] = True
  if entry == "observe":
    scene = perception.observe(rgb, seg, 3, patch=32, as_observed=as_observed)
  else:
    scene = perception.observe_masks(rgb, masks, 3, patch=32, as_observed=as_observed)

  np.testing.assert_array_equal(np.asarray(scene.valid), [True, True, False])
  rot = [AS_OBSERVED] * 2 if as_observed else list(BOX_BINS)
  np.testing.assert_array_equal(np.asarray(scene.poses),
                                [BOX_CELLS[0] + (rot[0],), BOX_CELLS[1] + (rot[1],), (0, 0, 0)])
  np.testing.assert_array_equal(np.asarray(scene.origin), [[12, 28], [52, 76], [0, 0]])
  (_, _, c0), (_, _, c1) = BOXES
  box0 = _box_patch(slice(6, 26), slice(12, 20), c0)  # rows 18:38 - 12, cols 40:48 - 28
  box1 = _box_patch(slice(13, 19), slice(4, 28), c1)  # rows 65:71 - 52, cols 80:104 - 76
  turned0 = _box_patch(slice(12, 20), slice(6, 26), c0)
  turned1 = _box_patch(slice(4, 28), slice(13, 19), c1)
  zero = np.zeros_like(box0)
  np.testing.assert_allclose(np.asarray(scene.observed), [box0, box1, zero], atol=1e-6)
  np.testing.assert_allclose(np.asarray(scene.patches),
                             [[box0, turned0], [turned1, box1], [zero, zero]], atol=1e-6)
  np.testing.assert_allclose(np.asarray(scene.background), np.broadcast_to(
      np.array(table) / 255.0, size + (3,)), atol=4 / 255)


def test_observe_errors_name_the_object():
  rgb, seg = _observation([((40.0, 40.0), 20, 10, 30.0, (10, 10, 200))] * 1)
  seg[seg == 1] = 3
  with pytest.raises(perception.ObservationError, match="object id 3"):
    perception.observe(rgb, seg, 2)
  with pytest.raises(perception.ObservationError, match="uint8"):
    perception.observe(rgb.astype(np.float32), seg, 4)
  with pytest.raises(perception.ObservationError, match="masks"):
    perception.observe_masks(rgb, np.zeros((2, 10, 10), bool))


def test_fill_median_and_inpaint_remove_objects():
  rgb, seg = _observation([((40.0, 60.0), 30, 12, 20.0, (250, 250, 250))])
  rgb[:, :64] = (100, 100, 100)  # a two-tone table: inpainting follows it
  rgb[seg == 1] = (250, 250, 250)
  for fill in ("inpaint", "median"):
    bg = perception.fill_background(rgb, seg == 1, seg == 0, fill)
    assert bg[seg == 1].max() < 200  # no object left


def test_nearest_warp_copies_the_rounded_source_pixel_or_zero():
  """``_warp_nearest`` against its definition: output pixel (r, c) is the source pixel at
  the rounded ``source_points``, zero where that lies off the image (maps that send points
  far off it, and shifts by exactly half a pixel, included)."""
  rng = np.random.default_rng(3)
  src = rng.random((37, 53, 4)).astype(np.float32)
  maps = [np.array([[1.0, 0.0, -10.5], [0.0, 1.0, -3.5]]),
          np.array([[0.0, 1.0, 400.0], [-1.0, 0.0, -900.0]])]
  maps += [np.hstack([rng.normal(size=(2, 2)) * 2, rng.normal(size=(2, 1)) * 40])
           for _ in range(20)]
  for m in maps:
    x, y = (np.rint(v).astype(np.int64) for v in perception.source_points(m, 24))
    inside = (x >= 0) & (x < 53) & (y >= 0) & (y < 37)
    want = np.zeros((24, 24, 4), np.float32)
    want[inside] = src[y[inside], x[inside]]
    assert np.array_equal(perception._warp_nearest(src, m, 24), want)


def test_premultiplied_source_equals_the_whole_image_formula():
  """Computed on the mask's bounding box only, the same bits as over the whole image."""
  rng = np.random.default_rng(4)
  rgb = rng.integers(0, 256, (40, 60, 3), dtype=np.uint8)
  for mask in (rng.random((40, 60)) > 0.97, np.zeros((40, 60), bool)):
    alpha = mask.astype(np.float32)
    want = np.concatenate([rgb.astype(np.float32) / 255.0 * alpha[..., None],
                           alpha[..., None]], -1)
    assert perception._premultiplied(rgb, mask).tobytes() == want.tobytes()
