"""Which actions are valid in a planning state (DESIGN "State, actions and the tree").

An action ``[4] int32`` = (object, grid row, grid col, rotation bin) of the patch-shift
dynamics (``tsjax.dynamics``) is valid when the object's footprint (patch alpha >
``dynamics.ALPHA_ON``) at the target lies inside the workspace (``camera.TABLE_X/TABLE_Y``
in pixels) and overlaps no other object's footprint; with the hand check
(``footprints(..., hands=True)``) the object must also have a feasible grasp and its hand
at the target (``PatchScene.hands``, ``tsjax.hands``) must overlap no other object.
Because patches never change during a search, the pairwise footprint overlaps at every
relative cell offset, and the overlaps of every placement with each object as observed,
are computed once per scene (``footprints``); ``valid_actions`` for a state is then a
table lookup of O(N² R Hg Wg), not an O(N R Hg Wg P²) correlation.

Every function here takes ONE example; vmap at the edge. The exception,
``footprints_batch``, IS that edge for batches on CPU, where a vmapped strided convolution
runs 2-10× slower than a loop over the examples (measured in
``experiments/benchmarks/search.py``). Grid shapes are static arguments
(``grid=(Hg, Wg)``), image and patch sizes come from the array shapes.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import camera
from tsjax.dynamics import canvas_pads, cell_corners, covers, is_observed, scene_sizes
from tsjax.types import Array, PatchScene


class Footprints(NamedTuple):
  """What ``valid_actions`` needs of a scene, computed once per scene by ``footprints``."""

  inside: Array  # [N, Hg, Wg, R] bool, footprint of (n, r) at cell (i, j) in the workspace
  overlap: Array  # [N, R, N, R, Ur + 1, Uc + 1] bool, footprints of (n, r) and (m, s) overlap
  #                 when n's patch sits at the (row, col) offset of index (u, v) from m's
  #                 (see ``offset_index``); the last row and column (no overlap) are False.
  observed: Array | None = None  # [N, R, N, Hg, Wg] bool, (n, r) at cell (i, j) overlaps
  #                 object m as observed (None for scenes without an observed layer)


# --- static geometry (numpy, from shapes) -------------------------------------------------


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


# --- per-scene tables and per-state validity ------------------------------------------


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
               table_x=camera.TABLE_X, table_y=camera.TABLE_Y, clearance: int = 0,
               hands: bool = False) -> Footprints:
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
    hands: check the hand too (static; the scene must carry ``hands``, ``tsjax.hands``):
      what moving object n at bin r must keep off the other objects' footprints (as they
      are, and as observed) is its grown footprint together with its hand of bin r (the
      fingers may not come down on another object; the others' hands are not there); an
      object whose hand has no pixel (no feasible grasp) is never inside, so it has no
      valid move. The workspace test stays the object's own grown footprint.

  Returns:
    Footprints.

  Raises:
    ValueError: ``hands`` on a scene without hands.
  """
  (h, w), n, r, p = scene_sizes(scene)
  tops, lefts = cell_corners((h, w), grid, p)
  row_lo, row_hi, col_lo, col_hi = workspace_pixels((h, w), table_x, table_y)
  feet = covers(scene.patches)  # [N, R, P, P]
  moving = grow(feet, clearance)
  reach = moving  # [N, R, P, P], what a placement keeps off the others
  if hands:
    if scene.hands is None:
      raise ValueError("footprints: hands=True needs a scene with hands (tsjax.hands."
                       "with_hands)")
    reach = moving | scene.hands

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
  if hands:
    graspable = scene.hands.any((1, 2, 3))  # [N]
    inside = inside & graspable[:, None, None, None]

  # Pairwise overlaps at every relative offset two cells can have. A grown footprint meets
  # a plain one exactly when the two are within ``clearance`` pixels (Chebyshev), which is
  # symmetric in the pair; with hands it is not.
  ro, _, co, _ = offset_index((h, w), grid, p)
  f = feet.reshape(n * r, p, p).astype(jnp.float32)
  g = reach.reshape(n * r, p, p).astype(jnp.float32)
  if _is_progression(ro) and _is_progression(co):
    pairs = _overlaps_strided(f, g, ro, co, symmetric=not hands)
  else:
    pairs = _overlaps_listed(f, g, ro, co)
  pairs = pairs.reshape(n, r, n, r, ro.size, co.size)
  overlap = jnp.pad(pairs, ((0, 0),) * 4 + ((0, 1), (0, 1)))
  observed = (None if scene.observed is None
              else _observed_overlaps(scene, reach, grid))
  return Footprints(inside=inside, overlap=overlap, observed=observed)


def _observed_overlaps(scene: PatchScene, feet: Array, grid: tuple[int, int]) -> Array:
  """[N, R, N(m), Hg, Wg] bool: footprint (n, r) of ``feet`` [N, R, P, P] (grown by the
  clearance, with the hand) at cell (i, j) shares a pixel with object m's observed footprint at its
  origin. One correlation of the N observed footprint canvases with the N·R footprints,
  read at the cell corners (strided when they are an arithmetic progression, else one
  window per cell)."""
  (h, w), n, r, p = scene_sizes(scene)
  hg, wg = grid
  pt, pb, pl, pr = canvas_pads((h, w), grid, p)
  obs = covers(scene.observed).astype(jnp.float32)  # [N, P, P]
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


def _overlaps_strided(f: Array, g: Array, ro: np.ndarray, co: np.ndarray,
                      symmetric: bool = True) -> Array:
  """[NR, NR, Ur, Uc] overlaps of moving footprints ``g`` with footprints ``f`` (both
  [NR, P, P]) when the offsets are arithmetic progressions (integer cell sizes): a strided
  correlation, out[x, y, u, v] = sum_ab g_x[a, b] f_y[a + du, b + dv], which XLA runs as
  one well-shaped matrix product (im2col). Offsets are symmetric; when overlap(x, y, d) =
  overlap(y, x, -d) (``symmetric``: ``g`` is ``f`` grown, and nearness is symmetric) only
  the rows du >= 0 are computed, else (a hand in ``g``) every row."""
  step_r = int(ro[1] - ro[0]) if ro.size > 1 else 1
  step_c = int(co[1] - co[0]) if co.size > 1 else 1
  # ro[ro.size // 2] == 0: the rows from the middle on are du >= 0
  top = 0 if symmetric else -int(ro[0])
  lhs = jnp.pad(f, ((0, 0), (top, int(ro[-1])), (-int(co[0]), int(co[-1]))))[..., None]
  rhs = g.transpose(1, 2, 0)[:, :, None, :]  # [P, P, 1, NR (x)]
  out = jax.lax.conv_general_dilated(lhs, rhs, (step_r, step_c), "VALID",
                                     dimension_numbers=("NHWC", "HWIO", "NHWC"))
  if not symmetric:
    return out.transpose(3, 0, 1, 2) > 0.5  # [NR (x), NR (y), Ur, Uc]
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
                     use_map: bool | None = None, clearance: int = 0, hands: bool = False
                     ) -> Footprints:
  """``footprints`` of a batch of scenes [B, ...]. On CPU one scene after another
  (``lax.map``): a vmapped strided correlation becomes a grouped convolution, much slower
  there."""
  if use_map is None:
    use_map = jax.default_backend() == "cpu"
  one = lambda s: footprints(s, grid, clearance=clearance, hands=hands)
  return jax.lax.map(one, scenes) if use_map else jax.vmap(one)(scenes)


def collisions(scene: PatchScene, poses: Array, fp: Footprints,
               grid: tuple[int, int] = camera.DEFAULT_GRID) -> Array:
  """[N, Hg, Wg, R] bool: moving object n to (i, j, r) overlaps another valid object's
  footprint where it stands in ``poses`` (at its cell, or as observed)."""
  (h, w), n, _, p = scene_sizes(scene)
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
                  grid: tuple[int, int] = camera.DEFAULT_GRID, clearance: int = 0,
                  hands: bool = False) -> Array:
  """[N, Hg, Wg, R] bool: actions whose footprint is inside the workspace and overlaps no
  other object (DESIGN "State, actions and the tree"). A state with none is terminal.

  Args:
    scene: one PatchScene.
    poses: [N, 3] int32 state.
    fp: ``footprints(scene, grid)`` if already computed (the search computes it once).
    clearance, hands: see ``footprints`` (used only when ``fp`` is None).
    grid: (Hg, Wg), static.
  """
  if fp is None:
    fp = footprints(scene, grid, clearance=clearance, hands=hands)
  return in_workspace(scene, fp) & ~collisions(scene, poses, fp, grid)
