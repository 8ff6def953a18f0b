"""Action validity: the per-scene tables and valid_actions against a brute-force numpy
reference, clearance, footprints reused after moves, the batched tables, the workspace."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tests.patch_toys import GRID, SIZE, placed_np, random_scene
from tsjax import camera, dynamics, validity
from tsjax.types import AS_OBSERVED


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


def footprint_pixels(scene, n, i, j, r, grid=GRID, clearance=0, hand=False):
  patch, top, left = placed_np(scene, n, i, j, r, grid)
  feet = grow_np(patch[..., 3] > 0.5, clearance)
  if hand:
    feet = feet | np.asarray(scene.hands)[n, r]
  a, b = np.nonzero(feet)
  return a + top, b + left


def valid_np(scene, poses, grid=GRID, clearance=0, hands=False):
  """Reference validity: the moving footprint's pixels, grown by ``clearance``, on the
  table and disjoint from the others' footprints as they are; with ``hands``, an object
  with a hand of some pixel whose hand too is disjoint from the others."""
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
          if hands:
            on_table = on_table and np.asarray(scene.hands)[n].any()
            ys, xs = footprint_pixels(scene, n, i, j, r, grid, clearance, hand=True)
          free = not (set(zip(ys.tolist(), xs.tolist())) & occ)
          out[n, i, j, r] = on_table and free
  return out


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
  got = jax.jit(lambda s: validity.valid_actions(s, s.poses, grid=grid))(scene)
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
  plain = np.asarray(validity.valid_actions(scene, scene.poses, None, grid))
  got = jax.jit(lambda s: validity.valid_actions(s, s.poses, None, grid, clearance=k))(scene)
  np.testing.assert_array_equal(np.asarray(got), valid_np(scene, scene.poses, grid, k))
  assert np.asarray(got).sum() < plain.sum() and not (np.asarray(got) & ~plain).any()


def with_random_hands(scene, seed):
  """``scene`` with random hands: two small blocks per (object, bin) off the patch's
  centre, at different places in each bin; object 1 has none (no feasible grasp)."""
  rng = np.random.default_rng(seed)
  n, r, p = scene.patches.shape[:3]
  hands = np.zeros((n, r, p, p), bool)
  for i in range(n):
    for b in range(r):
      for _ in range(2):
        a, c = rng.integers(0, p - 2, 2)
        hands[i, b, a:a + 2, c:c + 3] = True
  hands[1] = False
  return scene._replace(hands=jnp.asarray(hands))


@pytest.mark.parametrize("seed,grid,observed,k", [
    (8, GRID, True, 0), (9, (4, 6), True, 1), (0, GRID, False, 1), (7, (4, 6), False, 0)])
def test_hands_keep_off_the_others_and_need_a_grasp(seed, grid, observed, k):
  """With ``hands`` the moving footprint (grown by the clearance) and its hand of the bin
  keep off the others' plain footprints, at cells (listed and strided offsets, every
  offset: the hand makes the pairs asymmetric) and as observed; an object without a hand
  pixel has no valid move. Off, the tables are those of the scene without hands."""
  scene = with_random_hands(random_scene(seed, n=4, observed=observed), seed)
  q = np.array(scene.poses)
  q[:, :2] %= np.array(grid)
  scene = scene._replace(poses=jnp.asarray(q))
  got = jax.jit(lambda s: validity.valid_actions(s, s.poses, None, grid, k, hands=True))(scene)
  expect = valid_np(scene, scene.poses, grid, k, hands=True)
  plain = valid_np(scene, scene.poses, grid, k)
  assert expect.any() and not expect[1].any() and (plain & ~expect)[[0, 2, 3]].any()
  np.testing.assert_array_equal(np.asarray(got), expect)
  off = validity.footprints(scene, grid, clearance=k)
  for x, y in zip(off, validity.footprints(scene._replace(hands=None), grid, clearance=k)):
    np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.parametrize("observed", [False, True])
def test_valid_actions_after_moves_reuse_footprints(observed):
  scene = random_scene(6, n=3, observed=observed)
  fp = validity.footprints(scene, GRID)
  poses = scene.poses
  for action in ([0, 1, 1, 0], [1, 4, 6, 1], [2, 2, 3, 1]):
    poses = dynamics.apply(scene, poses, jnp.array(action))
    got = jax.jit(lambda q: validity.valid_actions(scene, q, fp, grid=GRID))(poses)
    np.testing.assert_array_equal(np.asarray(got), valid_np(scene, poses))


@pytest.mark.parametrize("observed", [False, True])
def test_footprints_batch_paths_agree(observed):
  scenes = jax.tree.map(lambda *x: jnp.stack(x), random_scene(1, observed=observed),
                        random_scene(2, observed=observed))
  for grid in (GRID, (4, 6)):
    a, b = jax.jit(lambda s: (validity.footprints_batch(s, grid, use_map=True),
                              validity.footprints_batch(s, grid, use_map=False)))(scenes)
    assert (a.observed is not None) == observed
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
      np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_default_workspace_pixels():
  assert validity.workspace_pixels(camera.DEFAULT_SIZE) == (7, 88, 9, 118)
