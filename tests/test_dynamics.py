import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tsjax import dynamics
from tsjax import camera
from tsjax.types import AS_OBSERVED, PatchScene

SIZE = (32, 48)
GRID = (6, 8)  # cells of 5.33 × 6 pixels: non-integer strides on purpose
P = 12


def _blob(rng, patch):
  """[P, P, 4] a random soft-edged ellipse of one colour."""
  yy, xx = np.mgrid[:patch, :patch] + 0.5 - patch / 2
  a, b = rng.uniform(1.5, patch / 2 - 0.5, 2)
  t = rng.uniform(0, np.pi)
  u = (xx * np.cos(t) + yy * np.sin(t)) / a
  v = (-xx * np.sin(t) + yy * np.cos(t)) / b
  out = np.zeros((patch, patch, 4), np.float32)
  out[..., :3] = rng.uniform(0, 1, 3)
  out[..., 3] = np.clip(1.5 - (u ** 2 + v ** 2), 0, 1)
  return out


def random_scene(seed, n=4, r=2, valid=None, size=SIZE, patch=P, observed=False):
  """Random blobs as patches (soft edges), a random background, random poses. With
  ``observed``, also observed patches at random origins (some off the image's edge), and
  about half the objects start AS_OBSERVED."""
  rng = np.random.default_rng(seed)
  h, w = size
  bg = rng.uniform(0.2, 0.8, (h, w, 3)).astype(np.float32)
  patches = np.stack([np.stack([_blob(rng, patch) for _ in range(r)]) for _ in range(n)])
  if valid is None:
    valid = np.ones(n, bool)
  poses = np.stack([rng.integers(0, GRID[0], n), rng.integers(0, GRID[1], n),
                    rng.integers(0, r, n)], -1).astype(np.int32)
  scene = PatchScene(jnp.asarray(bg), jnp.asarray(patches), jnp.asarray(valid),
                     jnp.asarray(poses))
  if not observed:
    return scene
  seen = np.stack([_blob(rng, patch) for _ in range(n)])
  origin = np.stack([rng.integers(-patch // 2, h - patch // 2, n),
                     rng.integers(-patch // 2, w - patch // 2, n)], -1).astype(np.int32)
  poses[rng.uniform(size=n) < 0.5, 2] = AS_OBSERVED
  return scene._replace(poses=jnp.asarray(poses), observed=jnp.asarray(seen),
                        origin=jnp.asarray(origin))


def corners_np(size, grid, patch):
  h, w = size
  hg, wg = grid
  tops = [int(np.floor((i + 0.5) * h / hg - patch / 2 + 0.5)) for i in range(hg)]
  lefts = [int(np.floor((j + 0.5) * w / wg - patch / 2 + 0.5)) for j in range(wg)]
  return tops, lefts


def placed_np(scene, n, i, j, r, grid=GRID):
  """(patch [P, P, 4], top, left) of object n at pose (i, j, r): its cell's corner and
  bin, or its observed patch at its origin when r is AS_OBSERVED."""
  if r == AS_OBSERVED:
    top, left = np.asarray(scene.origin)[n]
    return np.asarray(scene.observed, np.float64)[n], int(top), int(left)
  tops, lefts = corners_np(scene.background.shape[:2], grid, scene.patches.shape[2])
  return np.asarray(scene.patches, np.float64)[n, r], tops[i], lefts[j]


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


def grow_np(mask, k):
  """A (2k+1)² square dilation of a [P, P] bool mask inside its own array."""
  out = mask.copy()
  p = mask.shape[0]
  for du in range(-k, k + 1):
    for dv in range(-k, k + 1):
      shifted = np.zeros_like(mask)
      shifted[max(du, 0):p + min(du, 0), max(dv, 0):p + min(dv, 0)] = \
          mask[max(-du, 0):p + min(-du, 0), max(-dv, 0):p + min(-dv, 0)]
      out |= shifted
  return out


def footprint_pixels(scene, n, i, j, r, grid=GRID, clearance=0):
  patch, top, left = placed_np(scene, n, i, j, r, grid)
  a, b = np.nonzero(grow_np(patch[..., 3] > 0.5, clearance))
  return a + top, b + left


def valid_np(scene, poses, grid=GRID, clearance=0):
  """Reference validity: the moving footprint's pixels, grown by ``clearance``, on the
  table and disjoint from the others' footprints as they are."""
  n_obj, r_bins = scene.patches.shape[:2]
  poses = np.asarray(poses)
  valid = np.asarray(scene.valid)
  r0, c0 = camera.table_to_pixel(camera.TABLE_X[1], camera.TABLE_Y[1], SIZE)
  r1, c1 = camera.table_to_pixel(camera.TABLE_X[0], camera.TABLE_Y[0], SIZE)
  out = np.zeros((n_obj, grid[0], grid[1], r_bins), bool)
  for n in range(n_obj):
    if not valid[n]:
      continue
    occ = set()
    for m in range(n_obj):
      if m != n and valid[m]:
        ys, xs = footprint_pixels(scene, m, *poses[m], grid=grid)
        occ |= set(zip(ys.tolist(), xs.tolist()))
    for i in range(grid[0]):
      for j in range(grid[1]):
        for r in range(r_bins):
          ys, xs = footprint_pixels(scene, n, i, j, r, grid=grid, clearance=clearance)
          on_table = np.all((ys + 0.5 >= r0) & (ys + 0.5 <= r1) & (xs + 0.5 >= c0)
                            & (xs + 0.5 <= c1))
          free = not (set(zip(ys.tolist(), xs.tolist())) & occ)
          out[n, i, j, r] = on_table and free
  return out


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


@pytest.mark.parametrize("seed,grid,observed", [
    (0, GRID, False), (4, GRID, False), (5, (4, 6), False), (7, (4, 6), False),
    (8, GRID, True), (9, (4, 6), True), (10, (4, 6), True)])
def test_valid_actions_match_brute_force(seed, grid, observed):
  """6×8 cells of 5.33×6 px (listed offsets) and 4×6 cells of 8×8 px (strided correlation),
  with objects at cells and (``observed``) objects as observed."""
  scene = random_scene(seed, n=4, valid=np.array([True, True, True, seed != 4]),
                       observed=observed)
  q = np.array(scene.poses)
  q[:, :2] %= np.array(grid)
  scene = scene._replace(poses=jnp.asarray(q))
  assert not observed or (q[:, 2] == AS_OBSERVED).any()
  got = jax.jit(lambda s: dynamics.valid_actions(s, s.poses, grid=grid))(scene)
  expect = valid_np(scene, scene.poses, grid)
  assert expect.any() and not expect.all()  # the case is not trivial
  np.testing.assert_array_equal(np.asarray(got), expect)


@pytest.mark.parametrize("grid,observed,k", [(GRID, True, 1), ((4, 6), True, 2),
                                             ((4, 6), False, 1)])
def test_clearance_keeps_free_pixels_around_a_placement(grid, observed, k):
  """With clearance k the moving footprint is grown by k pixels: a placement keeps k free
  pixels from the other objects and from the workspace's edge; fewer actions stay valid."""
  scene = random_scene(11, n=4, observed=observed)
  q = np.array(scene.poses)
  q[:, :2] %= np.array(grid)
  scene = scene._replace(poses=jnp.asarray(q))
  plain = np.asarray(dynamics.valid_actions(scene, scene.poses, None, grid))
  got = jax.jit(lambda s: dynamics.valid_actions(s, s.poses, None, grid, clearance=k))(scene)
  np.testing.assert_array_equal(np.asarray(got), valid_np(scene, scene.poses, grid, k))
  assert np.asarray(got).sum() < plain.sum() and not (np.asarray(got) & ~plain).any()


@pytest.mark.parametrize("observed", [False, True])
def test_valid_actions_after_moves_reuse_footprints(observed):
  scene = random_scene(6, n=3, observed=observed)
  fp = dynamics.footprints(scene, GRID)
  poses = scene.poses
  for action in ([0, 1, 1, 0], [1, 4, 6, 1], [2, 2, 3, 1]):
    poses = dynamics.apply(scene, poses, jnp.array(action))
    got = jax.jit(lambda q: dynamics.valid_actions(scene, q, fp, grid=GRID))(poses)
    np.testing.assert_array_equal(np.asarray(got), valid_np(scene, poses))


@pytest.mark.parametrize("observed", [False, True])
def test_footprints_batch_paths_agree(observed):
  scenes = jax.tree.map(lambda *x: jnp.stack(x), random_scene(1, observed=observed),
                        random_scene(2, observed=observed))
  for grid in (GRID, (4, 6)):
    a, b = jax.jit(lambda s: (dynamics.footprints_batch(s, grid, use_map=True),
                              dynamics.footprints_batch(s, grid, use_map=False)))(scenes)
    assert (a.observed is not None) == observed
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
      np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_one_example_only():
  scene = random_scene(0)
  batched = jax.tree.map(lambda x: x[None], scene)
  with pytest.raises(ValueError, match="ONE scene"):
    dynamics.composite(batched, scene.poses, grid=GRID)


def test_default_geometry_cells_are_integer_pixels():
  tops, lefts = dynamics.cell_corners(camera.DEFAULT_SIZE, camera.DEFAULT_GRID, 64)
  np.testing.assert_array_equal(tops, 8 * np.arange(12) + 4 - 32)
  np.testing.assert_array_equal(lefts, 8 * np.arange(16) + 4 - 32)
  assert dynamics.workspace_pixels(camera.DEFAULT_SIZE) == (7, 88, 9, 118)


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
