"""The patch-shift dynamics: composites against a pixel-by-pixel numpy reference, one
object's footprint, the move, the batched painter, and the default grid's geometry."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tests.patch_toys import GRID, SIZE, placed_np, random_scene
from tsjax import camera, dynamics


def composite_np(scene, poses, visible=None):
  """Reference: blend each object's patch pixel by pixel, in object order."""
  bg = np.asarray(scene.background, np.float64).copy()
  h, w = bg.shape[:2]
  mask = np.zeros((h, w), bool)
  show = np.asarray(scene.valid) & (True if visible is None else np.asarray(visible))
  for n, (i, j, r) in enumerate(np.asarray(poses)):
    if not show[n]:
      continue
    patch, top, left = placed_np(scene, n, i, j, r)
    p = patch.shape[0]
    for a in range(p):
      for b in range(p):
        y, x = top + a, left + b
        if 0 <= y < h and 0 <= x < w:
          al = patch[a, b, 3]
          bg[y, x] = al * patch[a, b, :3] + (1 - al) * bg[y, x]
          mask[y, x] |= al > 0.5
  return bg, mask


@pytest.mark.parametrize("seed,observed", [(0, False), (1, False), (2, False), (3, True),
                                           (4, True)])
def test_composite_matches_numpy_reference(seed, observed):
  scene = random_scene(seed, valid=np.array([True, True, False, True]), observed=observed)
  poses = scene.poses
  visible = np.array([True, False, True, True]) if seed == 2 else None
  rgb, mask = jax.jit(lambda s, q, v: dynamics.composite(s, q, v, grid=GRID))(
      scene, poses, None if visible is None else jnp.asarray(visible))
  rgb_np, mask_np = composite_np(scene, poses, visible)
  np.testing.assert_allclose(np.asarray(rgb), rgb_np, atol=1e-5)
  np.testing.assert_array_equal(np.asarray(mask), mask_np)
  occ = dynamics.occupancy(scene, poses, None if visible is None else jnp.asarray(visible),
                           grid=GRID)
  np.testing.assert_array_equal(np.asarray(occ), mask_np)


def test_composite_vmaps_over_states():
  scene = random_scene(3)
  rng = np.random.default_rng(0)
  poses = np.stack([rng.integers(0, GRID[0], (5, 4)), rng.integers(0, GRID[1], (5, 4)),
                    rng.integers(0, 2, (5, 4))], -1).astype(np.int32)
  rgb, mask = jax.jit(jax.vmap(lambda q: dynamics.composite(scene, q, grid=GRID)))(
      jnp.asarray(poses))
  for k in range(5):
    rgb_np, mask_np = composite_np(scene, poses[k])
    np.testing.assert_allclose(np.asarray(rgb[k]), rgb_np, atol=1e-5)
    np.testing.assert_array_equal(np.asarray(mask[k]), mask_np)


@pytest.mark.parametrize("observed", [False, True])
def test_footprint_is_the_mask_of_one_object_alone(observed):
  scene = random_scene(12, valid=np.array([True, True, False, True]), observed=observed)
  lay = dynamics.layers(scene)
  one = jax.jit(lambda q, k: dynamics.footprint(lay, q, k, GRID))
  for k in range(4):
    _, mask_np = composite_np(scene, scene.poses, np.arange(4) == k)
    np.testing.assert_array_equal(np.asarray(one(scene.poses, k)), mask_np)
  assert not np.asarray(one(scene.poses, 2)).any()  # the padding object


def test_apply_moves_one_object():
  scene = random_scene(0)
  poses = scene.poses
  out = dynamics.apply(scene, poses, jnp.array([2, 5, 7, 1]))
  expect = np.asarray(poses).copy()
  expect[2] = (5, 7, 1)
  np.testing.assert_array_equal(np.asarray(out), expect)


def test_one_example_only():
  scene = random_scene(0)
  batched = jax.tree.map(lambda x: x[None], scene)
  with pytest.raises(ValueError, match="ONE scene"):
    dynamics.composite(batched, scene.poses, grid=GRID)


def test_default_geometry_cells_are_integer_pixels():
  tops, lefts = dynamics.cell_corners(camera.DEFAULT_SIZE, camera.DEFAULT_GRID, 64)
  np.testing.assert_array_equal(tops, 8 * np.arange(12) + 4 - 32)
  np.testing.assert_array_equal(lefts, 8 * np.arange(16) + 4 - 32)


@pytest.mark.parametrize("use_map,observed", [(True, False), (False, False), (True, True),
                                              (False, True)])
def test_paint_batch_matches_reference(use_map, observed):
  scenes = [random_scene(s, valid=np.array([True, s != 1, True, True]), observed=observed)
            for s in range(2)]
  batch = jax.tree.map(lambda *x: jnp.stack(x), *scenes)
  rng = np.random.default_rng(1)
  poses = np.stack([rng.integers(0, GRID[0], (2, 3, 4)), rng.integers(0, GRID[1], (2, 3, 4)),
                    rng.integers(-1 if observed else 0, 2, (2, 3, 4))], -1).astype(np.int32)
  visible = rng.uniform(size=(2, 3, 4)) < 0.7
  lay = jax.vmap(dynamics.layers)(batch)
  rgb, mask = jax.jit(lambda l, q, v: dynamics.paint_batch(l, q, GRID, use_map, v))(
      lay, poses, visible)
  assert rgb.shape == (2, 3) + SIZE + (3,)
  for b in range(2):
    for s in range(3):
      rgb_np, mask_np = composite_np(scenes[b], poses[b, s], visible[b, s])
      np.testing.assert_allclose(np.asarray(rgb[b, s]), rgb_np, atol=1e-5)
      np.testing.assert_array_equal(np.asarray(mask[b, s]), mask_np)
