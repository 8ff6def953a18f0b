"""Random patch scenes shared by the tests of the dynamics and of validity: soft-edged
blobs as patches over a random background, and where each object's patch lands."""

import jax.numpy as jnp
import numpy as np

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
