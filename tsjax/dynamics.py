"""Patch-shift dynamics: planning states are object poses, images are pasted patches.

Paper §V-C: instead of simulating, the next state's image is made by moving each object's
image patch. A state is ``poses [N, 3]`` = (grid row, grid col, rotation bin) per object; its
image is ``composite(scene, poses)``: every valid object's pre-rotated RGBA patch pasted,
centred at its cell centre, over the object-free background with integer
``lax.dynamic_update_slice`` pastes (no interpolation). An object whose bin is
``AS_OBSERVED`` has not moved since the observation: its unrotated patch goes back to the
pixel it came from (``PatchScene.origin``), so the root state's image is the observation.

An action ``[4] int32`` = (object, grid row, grid col, rotation bin) moves one object.
It is valid when the object's footprint (patch alpha > 0.5) at the target lies inside the
workspace (``camera.TABLE_X/TABLE_Y`` in pixels) and overlaps no other object's footprint.
Because patches never change during a search, the pairwise footprint overlaps at every
relative cell offset, and the overlaps of every placement with each object as observed,
are computed once per scene (``footprints``); ``valid_actions`` for a
state is then a table lookup of O(N² R Hg Wg), not an O(N R Hg Wg P²) correlation.

Every function here takes ONE example; vmap at the edge. The two exceptions,
``paint_batch`` and ``footprints_batch``, ARE that edge for batches on CPU, where a vmapped
``dynamic_update_slice`` or strided convolution runs 2-10× slower than a loop over the
examples (measured in ``experiments/benchmarks/search.py``). Grid shapes are static
arguments (``grid=(Hg, Wg)``), image and patch sizes come from the array shapes.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import camera
from tsjax.types import AS_OBSERVED, Array, PatchScene

ALPHA_ON = 0.5  # a patch pixel belongs to the object's footprint above this alpha


class Footprints(NamedTuple):
  """What ``valid_actions`` needs of a scene, computed once per scene by ``footprints``."""

  inside: Array  # [N, Hg, Wg, R] bool, footprint of (n, r) at cell (i, j) in the workspace
  overlap: Array  # [N, R, N, R, Ur + 1, Uc + 1] bool, footprints of (n, r) and (m, s) overlap
  #                 when n's patch sits at the (row, col) offset of index (u, v) from m's
  #                 (see ``offset_index``); the last row and column (no overlap) are False.
  observed: Array | None = None  # [N, R, N, Hg, Wg] bool, (n, r) at cell (i, j) overlaps
  #                 object m as observed (None for scenes without an observed layer)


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


def _unique_offsets(corners: np.ndarray, patch: int):
  """Relative patch offsets between any two cells of one axis that can overlap (|d| < P).

  Returns:
    (offsets [U] int32, index [G, G] int32) with ``index[i, k]`` the position of
    ``corners[i] - corners[k]`` in ``offsets``, or U where |d| >= P (never overlap).
  """
  d = corners[:, None] - corners[None, :]
  offsets = np.unique(d[np.abs(d) < patch]).astype(np.int32)
  index = np.full(d.shape, offsets.size, np.int32)
  near = np.abs(d) < patch
  index[near] = np.searchsorted(offsets, d[near])
  return offsets, index


def offset_index(size, grid, patch):
  """(row_offsets [Ur], row_index [Hg, Hg], col_offsets [Uc], col_index [Wg, Wg]); see
  ``Footprints.overlap``."""
  tops, lefts = cell_corners(size, grid, patch)
  ro, ri = _unique_offsets(tops, patch)
  co, ci = _unique_offsets(lefts, patch)
  return ro, ri, co, ci


def workspace_pixels(size: tuple[int, int], table_x=camera.TABLE_X, table_y=camera.TABLE_Y):
  """Inclusive pixel bounds (row_lo, row_hi, col_lo, col_hi) whose centres lie on the table."""
  r0, c0 = camera.table_to_pixel(table_x[1], table_y[1], size)  # far-left corner
  r1, c1 = camera.table_to_pixel(table_x[0], table_y[0], size)  # near-right corner
  row_lo, row_hi = int(np.ceil(r0 - 0.5)), int(np.floor(r1 - 0.5))
  col_lo, col_hi = int(np.ceil(c0 - 0.5)), int(np.floor(c1 - 0.5))
  return row_lo, row_hi, col_lo, col_hi


def _shapes(scene: PatchScene):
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
  """(weight, value) of RGBA patches [N, ..., P, P, 4]; zero weight for invalid n."""
  a = rgba[..., 3:]
  on = valid.astype(a.dtype).reshape(valid.shape + (1,) * (a.ndim - 1))
  weight = jnp.concatenate([a, a, a, (a > ALPHA_ON).astype(a.dtype)], -1) * on
  return weight, weight * jnp.concatenate([rgba[..., :3], jnp.ones_like(a)], -1)


def layers(scene: PatchScene) -> Layers:
  """The scene's ``Layers`` (invalid objects get zero weight, so they are never drawn)."""
  _shapes(scene)
  weight, value = _layer(scene.patches, scene.valid)
  background = jnp.concatenate([scene.background, jnp.zeros_like(scene.background[..., :1])], -1)
  if scene.observed is None:
    return Layers(background, weight, value)
  ow, ov = _layer(scene.observed, scene.valid)
  return Layers(background, weight, value, ow, ov, jnp.asarray(scene.origin, jnp.int32))


def _pads(size, grid, patch):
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
  pt, pb, pl, pr = _pads((h, w), grid, p)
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
  pt, pb, pl, pr = _pads((h, w), grid, p)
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
  (h, w), n, _, p = _shapes(scene)
  show = scene.valid if visible is None else scene.valid & visible
  occ = jnp.zeros((h + 2 * p, w + 2 * p), bool)
  feet = scene.patches[jnp.arange(n), jnp.maximum(poses[:, 2], 0), ..., 3] > ALPHA_ON
  if scene.observed is not None:
    feet = jnp.where(is_observed(poses)[:, None, None], scene.observed[..., 3] > ALPHA_ON, feet)
  t, l = _corners(poses, scene.origin, (h, w), grid, p)
  t, l = t + p, l + p
  for k in range(n):
    region = jax.lax.dynamic_slice(occ, (t[k], l[k]), (p, p))
    occ = jax.lax.dynamic_update_slice(occ, region | (feet[k] & show[k]), (t[k], l[k]))
  return occ[p:p + h, p:p + w]


# --- validity -----------------------------------------------------------------------------


def grow(feet: Array, pixels: int) -> Array:
  """Footprints [..., P, P] bool grown by ``pixels`` (Chebyshev: a (2k+1)² square dilation,
  clipped at the patch's edge)."""
  if pixels <= 0:
    return feet
  k = 2 * pixels + 1
  x = feet.astype(jnp.float32)
  lead = x.shape[:-2]
  x = x.reshape((-1,) + x.shape[-2:])
  x = jax.lax.reduce_window(x, 0.0, jax.lax.max, (1, k, k), (1, 1, 1), "SAME")
  return x.reshape(lead + x.shape[-2:]) > 0.5


def footprints(scene: PatchScene, grid: tuple[int, int] = camera.DEFAULT_GRID,
               table_x=camera.TABLE_X, table_y=camera.TABLE_Y, clearance: int = 0
               ) -> Footprints:
  """Per-scene tables for ``valid_actions``: workspace containment and pairwise overlaps.

  ``overlap[n, r, m, s, u, v]`` is whether footprint (n, r) placed at the (row, col) offset
  ``(row_offsets[u], col_offsets[v])`` pixels from footprint (m, s) shares a pixel with it:
  ``sum_ab F_nr[a, b] F_ms[a + du, b + dv] > 0``: with integer cell sizes one strided
  correlation of the footprints with each other, else one [NR, P²] × [P², NR] product per
  offset.

  Args:
    scene: one PatchScene.
    grid: (Hg, Wg), static.
    table_x, table_y: the workspace, metres (static).
    clearance: pixels a placement keeps free (static): the moving object's footprint is
      grown by it (``grow``, Chebyshev) before it is tested against the workspace and
      against the other objects' footprints as they are, so it stays ``clearance`` pixels
      from the workspace's edge and from any other object: room for a gripper's fingers,
      and for what a mask-level test cannot see (bodies whose masks only touch can
      interpenetrate by up to a pixel, 6 mm at 96×128).

  Returns:
    Footprints.
  """
  (h, w), n, r, p = _shapes(scene)
  tops, lefts = cell_corners((h, w), grid, p)
  row_lo, row_hi, col_lo, col_hi = workspace_pixels((h, w), table_x, table_y)
  feet = scene.patches[..., 3] > ALPHA_ON  # [N, R, P, P]
  moving = grow(feet, clearance)

  # Containment: the footprint's bounding box at each cell lies within the table's pixels.
  rows_on = moving.any(-1)  # [N, R, P]
  cols_on = moving.any(-2)
  idx = jnp.arange(p)
  big = p + 1
  rmin = jnp.min(jnp.where(rows_on, idx, big), -1)
  rmax = jnp.max(jnp.where(rows_on, idx, -big), -1)
  cmin = jnp.min(jnp.where(cols_on, idx, big), -1)
  cmax = jnp.max(jnp.where(cols_on, idx, -big), -1)
  t = jnp.asarray(tops)[:, None, None]  # [Hg, 1, 1]
  row_ok = (t + rmin[None] >= row_lo) & (t + rmax[None] <= row_hi)  # [Hg, N, R]
  l = jnp.asarray(lefts)[:, None, None]
  col_ok = (l + cmin[None] >= col_lo) & (l + cmax[None] <= col_hi)  # [Wg, N, R]
  inside = row_ok.transpose(1, 0, 2)[:, :, None, :] & col_ok.transpose(1, 0, 2)[:, None, :, :]

  # Pairwise overlaps at every relative offset two cells can have. A grown footprint meets
  # a plain one exactly when the two are within ``clearance`` pixels (Chebyshev), which is
  # symmetric in the pair, as the tables below assume.
  ro, _, co, _ = offset_index((h, w), grid, p)
  f = feet.reshape(n * r, p, p).astype(jnp.float32)
  g = moving.reshape(n * r, p, p).astype(jnp.float32)
  if _is_progression(ro) and _is_progression(co):
    pairs = _overlaps_strided(f, g, ro, co)
  else:
    pairs = _overlaps_listed(f, g, ro, co)
  pairs = pairs.reshape(n, r, n, r, ro.size, co.size)
  overlap = jnp.pad(pairs, ((0, 0),) * 4 + ((0, 1), (0, 1)))
  observed = (None if scene.observed is None
              else _observed_overlaps(scene, moving, grid))
  return Footprints(inside=inside, overlap=overlap, observed=observed)


def _observed_overlaps(scene: PatchScene, feet: Array, grid: tuple[int, int]) -> Array:
  """[N, R, N(m), Hg, Wg] bool: footprint (n, r) of ``feet`` [N, R, P, P] (grown by the
  clearance) at cell (i, j) shares a pixel with object m's observed footprint at its
  origin. One correlation of the N observed footprint canvases with the N·R footprints,
  read at the cell corners (strided when they are an arithmetic progression, else one
  window per cell)."""
  (h, w), n, r, p = _shapes(scene)
  hg, wg = grid
  pt, pb, pl, pr = _pads((h, w), grid, p)
  obs = (scene.observed[..., 3] > ALPHA_ON).astype(jnp.float32)  # [N, P, P]
  origin = jnp.asarray(scene.origin, jnp.int32)
  blank = jnp.zeros((h + pt + pb, w + pl + pr), jnp.float32)
  canvas = jax.vmap(lambda f, o: jax.lax.dynamic_update_slice(blank, f, (o[0] + pt, o[1] + pl)))(
      obs, origin)  # [N(m), H + pads, W_ + pads]
  tops, lefts = cell_corners((h, w), grid, p)
  kernel = feet.reshape(n * r, p, p).astype(jnp.float32)
  if _is_progression(tops) and _is_progression(lefts):
    sr = int(tops[1] - tops[0]) if hg > 1 else 1
    sc = int(lefts[1] - lefts[0]) if wg > 1 else 1
    lhs = canvas[:, pt + int(tops[0]):pt + int(tops[-1]) + p,
                 pl + int(lefts[0]):pl + int(lefts[-1]) + p, None]
    out = jax.lax.conv_general_dilated(lhs, kernel.transpose(1, 2, 0)[:, :, None, :], (sr, sc),
                                       "VALID", dimension_numbers=("NHWC", "HWIO", "NHWC"))
  else:
    corners = jnp.asarray(np.stack(np.meshgrid(tops + pt, lefts + pl, indexing="ij"), -1))

    def one_cell(c):
      win = jax.lax.dynamic_slice(canvas, (0, c[0], c[1]), (n, p, p))
      return win.reshape(n, p * p) @ kernel.reshape(n * r, p * p).T  # [N(m), NR]

    out = jax.lax.map(one_cell, corners.reshape(-1, 2)).reshape(hg, wg, n, n * r)
    out = out.transpose(2, 0, 1, 3)
  hit = out > 0.5  # [N(m), Hg, Wg, NR]
  return hit.reshape(n, hg, wg, n, r).transpose(3, 4, 0, 1, 2)


def _is_progression(offsets: np.ndarray) -> bool:
  return offsets.size < 3 or bool(np.all(np.diff(offsets) == offsets[1] - offsets[0]))


def _overlaps_strided(f: Array, g: Array, ro: np.ndarray, co: np.ndarray) -> Array:
  """[NR, NR, Ur, Uc] overlaps of moving footprints ``g`` with footprints ``f`` (both
  [NR, P, P]) when the offsets are arithmetic progressions (integer cell sizes): a strided
  correlation, out[x, y, u, v] = sum_ab g_x[a, b] f_y[a + du, b + dv], which XLA runs as
  one well-shaped matrix product (im2col). Offsets are symmetric, and overlap(x, y, d) =
  overlap(y, x, -d) (``g`` is ``f`` grown, and nearness is symmetric), so only the rows
  du >= 0 are computed."""
  step_r = int(ro[1] - ro[0]) if ro.size > 1 else 1
  step_c = int(co[1] - co[0]) if co.size > 1 else 1
  # ro[ro.size // 2] == 0: the rows from the middle on are du >= 0
  lhs = jnp.pad(f, ((0, 0), (0, int(ro[-1])), (-int(co[0]), int(co[-1]))))[..., None]
  rhs = g.transpose(1, 2, 0)[:, :, None, :]  # [P, P, 1, NR (x)]
  out = jax.lax.conv_general_dilated(lhs, rhs, (step_r, step_c), "VALID",
                                     dimension_numbers=("NHWC", "HWIO", "NHWC"))
  upper = out.transpose(3, 0, 1, 2) > 0.5  # [NR (x), NR (y), Ur // 2 + 1, Uc]: du >= 0
  lower = jnp.flip(upper[:, :, 1:], (2, 3)).transpose(1, 0, 2, 3)  # du < 0, from (y, x, -d)
  return jnp.concatenate([lower, upper], 2)


def _overlaps_listed(f: Array, g: Array, ro: np.ndarray, co: np.ndarray) -> Array:
  """[NR, NR, Ur, Uc] overlaps of moving ``g`` with ``f`` for arbitrary offset lists: one
  [NR, P²] × [P², NR] product per offset."""
  nr, p = f.shape[:2]
  fpad = jnp.pad(f, ((0, 0), (p, p), (p, p)))
  du = jnp.asarray(np.repeat(ro, co.size))
  dv = jnp.asarray(np.tile(co, ro.size))
  flat = g.reshape(nr, p * p)

  def one_offset(d):
    shifted = jax.lax.dynamic_slice(fpad, (0, p + d[0], p + d[1]), (nr, p, p))
    return flat @ shifted.reshape(nr, p * p).T > 0.5  # [NR (x), NR (y)]

  pairs = jax.lax.map(one_offset, jnp.stack([du, dv], -1))  # [Ur·Uc, NR, NR]
  return pairs.reshape(ro.size, co.size, nr, nr).transpose(2, 3, 0, 1)


def footprints_batch(scenes: PatchScene, grid: tuple[int, int] = camera.DEFAULT_GRID,
                     use_map: bool | None = None, clearance: int = 0) -> Footprints:
  """``footprints`` of a batch of scenes [B, ...]. On CPU one scene after another
  (``lax.map``): a vmapped strided correlation becomes a grouped convolution, much slower
  there."""
  if use_map is None:
    use_map = jax.default_backend() == "cpu"
  one = lambda s: footprints(s, grid, clearance=clearance)
  return jax.lax.map(one, scenes) if use_map else jax.vmap(one)(scenes)


def collisions(scene: PatchScene, poses: Array, fp: Footprints,
               grid: tuple[int, int] = camera.DEFAULT_GRID) -> Array:
  """[N, Hg, Wg, R] bool: moving object n to (i, j, r) overlaps another valid object's
  footprint where it stands in ``poses`` (at its cell, or as observed)."""
  (h, w), n, _, p = _shapes(scene)
  _, ri, _, ci = offset_index((h, w), grid, p)
  m = jnp.arange(n)
  per_m = fp.overlap[:, :, m, jnp.maximum(poses[:, 2], 0)]  # [N, R, N(m), Ur + 1, Uc + 1]
  u = jnp.asarray(ri)[:, poses[:, 0]]  # [Hg, N(m)]
  v = jnp.asarray(ci)[:, poses[:, 1]]  # [Wg, N(m)]
  hit = per_m[:, :, m[None, None, :], u[:, None, :], v[None, :, :]]  # [N, R, Hg, Wg, N(m)]
  if fp.observed is not None:
    seen = fp.observed.transpose(0, 1, 3, 4, 2)  # [N, R, Hg, Wg, N(m)]
    hit = jnp.where(is_observed(poses), seen, hit)
  others = scene.valid[None, :] & (m[:, None] != m[None, :])  # [N, N(m)]
  hit = jnp.any(hit & others[:, None, None, None, :], -1)  # [N, R, Hg, Wg]
  return hit.transpose(0, 2, 3, 1)


def in_workspace(scene: PatchScene, fp: Footprints) -> Array:
  """[N, Hg, Wg, R] bool: a valid object whose footprint at the target is on the table."""
  return fp.inside & scene.valid[:, None, None, None]


def valid_actions(scene: PatchScene, poses: Array, fp: Footprints | None = None,
                  grid: tuple[int, int] = camera.DEFAULT_GRID, clearance: int = 0) -> Array:
  """[N, Hg, Wg, R] bool: actions whose footprint is inside the workspace and overlaps no
  other object (DESIGN "State, actions and the tree"). A state with none is terminal.

  Args:
    scene: one PatchScene.
    poses: [N, 3] int32 state.
    fp: ``footprints(scene, grid)`` if already computed (the search computes it once).
    clearance: see ``footprints`` (used only when ``fp`` is None).
    grid: (Hg, Wg), static.
  """
  if fp is None:
    fp = footprints(scene, grid, clearance=clearance)
  return in_workspace(scene, fp) & ~collisions(scene, poses, fp, grid)
