"""Patch-shift dynamics: planning states are object poses, images are pasted patches.

Paper §V-C: instead of simulating, the next state's image is made by moving each object's
image patch. A state is ``poses [N, 3]`` = (grid row, grid col, rotation bin) per object; its
image is ``composite(scene, poses)``: every valid object's pre-rotated RGBA patch pasted,
centred at its cell centre, over the object-free background with integer
``lax.dynamic_update_slice`` pastes (no interpolation). An object whose bin is
``AS_OBSERVED`` has not moved since the observation: its unrotated patch goes back to the
pixel it came from (``PatchScene.origin``), so the root state's image is the observation.

An action ``[4] int32`` = (object, grid row, grid col, rotation bin) moves one object
(``apply``); which actions are valid is ``tsjax.validity``.

Every function here takes ONE example; vmap at the edge. The exception, ``paint_batch``, IS
that edge for batches on CPU, where a vmapped ``dynamic_update_slice`` runs 2-10× slower
than a loop over the examples (measured in ``experiments/benchmarks/search.py``). Grid
shapes are static arguments (``grid=(Hg, Wg)``), image and patch sizes come from the array
shapes.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import camera
from tsjax.types import AS_OBSERVED, Array, PatchScene

ALPHA_ON = 0.5  # a patch pixel belongs to the object's footprint above this alpha
_LEVELS = np.arange(256, dtype=np.float32) / np.float32(255.0)  # uint8 v -> v / 255 in f32


def to_unit(x: Array) -> Array:
  """Pixels as float32 in [0, 1]: uint8 v becomes exactly numpy's float32 v / 255 (a table
  lookup: XLA may turn a division into a multiplication, one ulp away), floats pass."""
  if x.dtype == jnp.uint8:
    return jnp.asarray(_LEVELS)[x]
  return x.astype(jnp.float32)


def covers(rgba: Array) -> Array:
  """[..., P, P] bool: the footprint of RGBA patches [..., P, P, 4] (alpha > ``ALPHA_ON``),
  uint8 (0-255) or float (0-1) alike."""
  return to_unit(rgba[..., 3]) > ALPHA_ON


# --- static geometry (numpy, from shapes) -------------------------------------------------


def cell_corners(size: tuple[int, int], grid: tuple[int, int], patch: int):
  """Top-left pixel of a P×P patch centred at each cell centre.

  Returns:
    (tops [Hg] int32, lefts [Wg] int32): ``floor(centre - P/2 + 1/2)``, so the patch's centre
    (continuous ``P/2``) lands within half a pixel of the cell centre.
  """
  hg, wg = grid
  rows, _ = camera.cell_center_pixel(np.arange(hg), 0, size, grid)
  _, cols = camera.cell_center_pixel(0, np.arange(wg), size, grid)
  tops = np.floor(np.asarray(rows) - patch / 2.0 + 0.5).astype(np.int32)
  lefts = np.floor(np.asarray(cols) - patch / 2.0 + 0.5).astype(np.int32)
  return tops, lefts


def scene_sizes(scene: PatchScene):
  """((H, W_), N, R, P) of ONE scene; a ValueError names the shapes of anything else."""
  if scene.background.ndim != 3 or scene.patches.ndim != 5:
    raise ValueError(
        "dynamics: expected ONE scene (background [H, W, 3], patches [N, R, P, P, 4]); got "
        f"background {scene.background.shape}, patches {scene.patches.shape} — vmap for a batch")
  h, w = scene.background.shape[:2]
  n, r, p = scene.patches.shape[:3]
  return (h, w), n, r, p


# --- state transitions --------------------------------------------------------------------


def is_observed(poses: Array) -> Array:
  """[N] bool: objects of a state that are still where they were observed."""
  return poses[..., 2] == AS_OBSERVED


def apply(scene: PatchScene, poses: Array, action: Array) -> Array:
  """The patch-shift transition (paper §V-C): object ``action[0]`` moves to cell
  (``action[1]``, ``action[2]``) with rotation bin ``action[3]`` (it leaves its observed
  pose for good).

  Args:
    scene: the PatchScene (unused: a move never changes the patches).
    poses: [N, 3] int32.
    action: [4] int32 (object, row, col, bin).

  Returns:
    [N, 3] int32 poses after the move.
  """
  del scene
  action = jnp.asarray(action, jnp.int32)
  return poses.at[action[0]].set(action[1:])


class Layers(NamedTuple):
  """A scene's patches in the form ``paint`` pastes them; made once per scene by ``layers``.

  Pasting layer (n, r) over a canvas pixel x (RGB + coverage) is
  ``x * (1 - weight) + value``: alpha compositing for RGB, a running max for coverage.
  """

  background: Array  # [H, W_, 4] float32, RGB of the object-free table and coverage 0
  weight: Array  # [N, R, P, P, 4] float32 (a, a, a, 1[a > ALPHA_ON]), zero for invalid n
  value: Array  # [N, R, P, P, 4] float32 weight * (rgb, 1), premultiplied
  observed_weight: Array | None = None  # [N, P, P, 4] the same of the observed patches
  observed_value: Array | None = None  # [N, P, P, 4]
  origin: Array | None = None  # [N, 2] int32 top-left pixel of each observed patch


def _layer(rgba: Array, valid: Array) -> tuple[Array, Array]:
  """(weight, value) float32 of RGBA patches [N, ..., P, P, 4] (uint8 or float in [0, 1]);
  zero weight for invalid n."""
  rgba = to_unit(rgba)
  a = rgba[..., 3:]
  on = valid.astype(a.dtype).reshape(valid.shape + (1,) * (a.ndim - 1))
  weight = jnp.concatenate([a, a, a, (a > ALPHA_ON).astype(a.dtype)], -1) * on
  return weight, weight * jnp.concatenate([rgba[..., :3], jnp.ones_like(a)], -1)


def layers(scene: PatchScene) -> Layers:
  """The scene's ``Layers`` (invalid objects get zero weight, so they are never drawn),
  float32 whether the scene stores uint8 or float pixels."""
  scene_sizes(scene)
  weight, value = _layer(scene.patches, scene.valid)
  bg = to_unit(scene.background)
  background = jnp.concatenate([bg, jnp.zeros_like(bg[..., :1])], -1)
  if scene.observed is None:
    return Layers(background, weight, value)
  ow, ov = _layer(scene.observed, scene.valid)
  return Layers(background, weight, value, ow, ov, jnp.asarray(scene.origin, jnp.int32))


def canvas_pads(size, grid, patch):
  """Canvas padding (top, bottom, left, right) that every cell's patch fits in, and every
  patch centred on a pixel of the image (an object as observed)."""
  tops, lefts = cell_corners(size, grid, patch)
  h, w = size
  m = patch // 2 + 1
  return (max(m, -int(tops.min())), max(m, int(tops.max()) + patch - h),
          max(m, -int(lefts.min())), max(m, int(lefts.max()) + patch - w))


def _corners(poses: Array, origin: Array | None, size, grid, patch) -> tuple[Array, Array]:
  """[N] top and [N] left pixel of each object's patch in state ``poses``: its cell's
  corner, or its ``origin`` while it is ``AS_OBSERVED``."""
  tops, lefts = cell_corners(size, grid, patch)
  t = jnp.asarray(tops)[poses[:, 0]]
  l = jnp.asarray(lefts)[poses[:, 1]]
  if origin is None:
    return t, l
  home = is_observed(poses)
  return jnp.where(home, origin[:, 0], t), jnp.where(home, origin[:, 1], l)


def _take(x: Array, index: tuple, b=None) -> Array:
  """``x[b, *index]`` as one ``dynamic_slice`` (``b`` None: ``x[*index]``), so a layer of
  a batch is read without copying the batch out first."""
  lead = tuple(index) if b is None else (b,) + tuple(index)
  start = lead + (0,) * (x.ndim - len(lead))
  return jax.lax.dynamic_slice(x, start, (1,) * len(lead) + x.shape[len(lead):]).reshape(
      x.shape[len(lead):])


def _layer_at(lay: Layers, poses: Array, k: int, b=None) -> tuple[Array, Array]:
  """(weight, value) [P, P, 4] of object k in state ``poses``: its bin's layer, or its
  observed one while it is ``AS_OBSERVED``."""
  rot = jnp.maximum(poses[k, 2], 0)
  wk, vk = _take(lay.weight, (k, rot), b), _take(lay.value, (k, rot), b)
  if lay.observed_weight is None:
    return wk, vk
  home = is_observed(poses)[k]
  return (jnp.where(home, _take(lay.observed_weight, (k,), b), wk),
          jnp.where(home, _take(lay.observed_value, (k,), b), vk))


def _paint(lay: Layers, poses: Array, show: Array | None, grid: tuple[int, int], b=None
           ) -> tuple[Array, Array]:
  """Paste every object's layer in object order; ``b`` indexes a batch of layers (the
  CPU path of ``paint_batch``), ``None`` means unbatched arrays."""
  pick = (lambda x: x) if b is None else (
      lambda x: jax.lax.dynamic_index_in_dim(x, b, keepdims=False))
  background = pick(lay.background)
  h, w = background.shape[:2]
  n, _, p = lay.weight.shape[-5:-2]
  pt, pb, pl, pr = canvas_pads((h, w), grid, p)
  canvas = jnp.pad(background, ((pt, pb), (pl, pr), (0, 0)))
  origin = None if lay.origin is None else pick(lay.origin)
  t, l = _corners(poses, origin, (h, w), grid, p)
  t, l = t + pt, l + pl
  for k in range(n):
    wk, vk = _layer_at(lay, poses, k, b)
    if show is not None:
      wk, vk = wk * show[k], vk * show[k]
    region = jax.lax.dynamic_slice(canvas, (t[k], l[k], 0), (p, p, 4))
    canvas = jax.lax.dynamic_update_slice(canvas, region * (1.0 - wk) + vk, (t[k], l[k], 0))
  out = canvas[pt:pt + h, pl:pl + w]
  return out[..., :3], out[..., 3] > 0.5


def paint(lay: Layers, poses: Array, visible: Array | None = None,
          grid: tuple[int, int] = camera.DEFAULT_GRID) -> tuple[Array, Array]:
  """``composite`` from precomputed ``Layers`` (one state); see ``composite``."""
  show = None if visible is None else visible.astype(lay.weight.dtype)
  return _paint(lay, poses, show, grid)


def footprint(lay: Layers, poses: Array, k,
              grid: tuple[int, int] = camera.DEFAULT_GRID) -> Array:
  """[H, W_] bool: object k's (an int or a traced [] index) footprint alone where it
  stands in ``poses`` (one state, one paste; what ``paint`` with only k visible gives as
  its mask)."""
  h, w = lay.background.shape[:2]
  p = lay.weight.shape[-3]
  pt, pb, pl, pr = canvas_pads((h, w), grid, p)
  t, l = _corners(poses, lay.origin, (h, w), grid, p)
  on = _layer_at(lay, poses, k)[0][..., 3] > 0.5
  canvas = jnp.zeros((h + pt + pb, w + pl + pr), bool)
  canvas = jax.lax.dynamic_update_slice(canvas, on, (t[k] + pt, l[k] + pl))
  return canvas[pt:pt + h, pl:pl + w]


def paint_batch(lay: Layers, poses: Array, grid: tuple[int, int] = camera.DEFAULT_GRID,
                use_map: bool | None = None, visible: Array | None = None
                ) -> tuple[Array, Array]:
  """Images of S states of each of B scenes: lay [B, ...], poses [B, S, N, 3] (and
  optionally visible [B, S, N] bool) -> (rgb [B, S, H, W_, 3], mask [B, S, H, W_]).

  On CPU the states are painted one after another (a ``fori_loop`` writing into the
  preallocated outputs), so every paste is an in-place ``dynamic_update_slice``; a vmap
  turns the pastes into scatters, 3-10× slower there. Elsewhere (``use_map=False``) it is a
  plain double vmap.
  """
  if use_map is None:
    use_map = jax.default_backend() == "cpu"
  bsz, s = poses.shape[:2]
  if not use_map:
    if visible is None:
      visible = jnp.ones(poses.shape[:3], bool)
    one = lambda l, q, v: paint(l, q, v, grid=grid)
    return jax.vmap(jax.vmap(one, (None, 0, 0)))(lay, poses, visible)
  flat = poses.reshape((bsz * s,) + poses.shape[2:])
  show = None if visible is None else visible.reshape(bsz * s, -1).astype(lay.weight.dtype)
  h, w = lay.background.shape[1:3]
  rgb0 = jnp.zeros((bsz * s, h, w, 3), lay.background.dtype)
  mask0 = jnp.zeros((bsz * s, h, w), bool)

  def body(i, out):
    rgb, mask = _paint(lay, flat[i], None if show is None else show[i], grid, b=i // s)
    return out[0].at[i].set(rgb), out[1].at[i].set(mask)

  rgb, mask = jax.lax.fori_loop(0, bsz * s, body, (rgb0, mask0))
  return rgb.reshape((bsz, s) + rgb.shape[1:]), mask.reshape((bsz, s) + mask.shape[1:])


def composite(scene: PatchScene, poses: Array, visible: Array | None = None,
              grid: tuple[int, int] = camera.DEFAULT_GRID) -> tuple[Array, Array]:
  """The image of a planning state (paper §V-C, Fig. 4): patches pasted at cell centres.

  Each valid (and visible) object's RGBA patch for its rotation bin is alpha-composited,
  in object order, over the background with its top-left at ``cell_corners`` (an object
  ``AS_OBSERVED``: its observed patch at its ``origin``); integer ``dynamic_update_slice``
  pastes on a padded canvas, no interpolation.

  Args:
    scene: one PatchScene.
    poses: [N, 3] int32 (row, col, bin or AS_OBSERVED).
    visible: optional [N] bool; hidden objects are left out (as are invalid ones).
    grid: (Hg, Wg), static.

  Returns:
    (rgb [H, W_, 3] float32 in [0, 1], mask [H, W_] bool union of the pasted footprints).
  """
  return paint(layers(scene), poses, visible, grid)


def occupancy(scene: PatchScene, poses: Array, visible: Array | None = None,
              grid: tuple[int, int] = camera.DEFAULT_GRID) -> Array:
  """[H, W_] bool: pixels covered by a valid (visible) object's footprint."""
  (h, w), n, _, p = scene_sizes(scene)
  show = scene.valid if visible is None else scene.valid & visible
  occ = jnp.zeros((h + 2 * p, w + 2 * p), bool)
  feet = covers(scene.patches[jnp.arange(n), jnp.maximum(poses[:, 2], 0)])
  if scene.observed is not None:
    feet = jnp.where(is_observed(poses)[:, None, None], covers(scene.observed), feet)
  t, l = _corners(poses, scene.origin, (h, w), grid, p)
  t, l = t + p, l + p
  for k in range(n):
    region = jax.lax.dynamic_slice(occ, (t[k], l[k]), (p, p))
    occ = jax.lax.dynamic_update_slice(occ, region | (feet[k] & show[k]), (t[k], l[k]))
  return occ[p:p + h, p:p + w]
