"""The compact planning state: PatchScenes (``tsjax.perception``) at a quarter of their memory
or less (uint8 pixels, patch sides cut to what their objects need, in steps of a quantum), and
their patches cropped or padded to one side so that B of them stack into a batch.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from tsjax.perception import ObservationError, default_patch_size


def _to_u8(x) -> np.ndarray:
  x = np.asarray(x)
  if x.dtype == np.uint8:
    return x
  return np.round(np.clip(x, 0.0, 1.0) * 255.0).astype(np.uint8)


def tight_patch_size(patches: np.ndarray, observed: np.ndarray | None, quantum: int,
                     hands: np.ndarray | None = None) -> int:
  """The smallest side P' = P - k·``quantum`` (k >= 0, P' >= ``quantum``; ``quantum`` even)
  whose centred P'×P' window holds every non-zero pixel of ``patches`` [..., P, P, 4],
  ``observed`` [..., P, P, 4] and ``hands`` [..., P, P]."""
  p = patches.shape[-2]
  if quantum < 2 or quantum % 2:
    raise ObservationError(f"tight_patch_size: quantum must be even and >= 2, got {quantum}")
  any_on = np.any(patches != 0, axis=tuple(range(patches.ndim - 3)) + (-1,))
  if observed is not None:
    any_on = any_on | np.any(observed != 0, axis=tuple(range(observed.ndim - 3)) + (-1,))
  if hands is not None:
    hands = np.asarray(hands)
    any_on = any_on | np.any(hands, axis=tuple(range(hands.ndim - 2)))
  most = max(0, (p - quantum) // quantum)  # steps that keep P' >= quantum
  rows, cols = np.nonzero(any_on)
  if rows.size == 0:
    return p - quantum * most
  # the narrowest empty border of the window, over its four sides
  margin = int(min(rows.min(), cols.min(), p - 1 - rows.max(), p - 1 - cols.max()))
  return p - quantum * min(most, margin // (quantum // 2))


def fit_side(patches, side: int):
  """RGBA patches [..., P, P, 4] (numpy or JAX) cropped or zero-padded about their centres
  to side ``side`` (P - ``side`` even), as a JAX array; pixels keep their offsets from the
  centre."""
  p = patches.shape[-2]
  if (p - side) % 2:
    raise ObservationError(f"fit_side: {p} -> {side} is not an even change")
  d = (p - side) // 2
  if d == 0:
    return jnp.asarray(patches)
  if d > 0:
    return jnp.asarray(patches[..., d:d + side, d:d + side, :])
  return jnp.pad(jnp.asarray(patches), [(0, 0)] * (patches.ndim - 3) + [(-d, -d)] * 2
                 + [(0, 0)])


def resize_patches(scene, patch: int):
  """The PatchScene with patches (and observed patches and hands) cropped or zero-padded
  about their centres to side ``patch`` (``fit_side``), observed origins moved to match:
  the composites, footprints and validity of every state stay the same as long as the crop
  cuts only zero pixels and ``patch`` differs from P by an even number."""
  p = scene.patches.shape[-2]
  if patch == p:
    return scene
  out = scene._replace(patches=fit_side(scene.patches, patch))
  if scene.hands is not None:
    out = out._replace(hands=fit_side(scene.hands[..., None], patch)[..., 0])
  if scene.observed is not None:
    out = out._replace(observed=fit_side(scene.observed, patch),
                       origin=jnp.asarray(np.asarray(scene.origin) + (p - patch) // 2,
                                          jnp.int32))
  return out


def patch_quantum(size: tuple[int, int]) -> int:
  """Step of compact patch sides at image ``size``: a quarter of the default side, even
  (16 px at 96×128, 60 at 360×480), so a batch compiles for at most four sides."""
  return max(2, 2 * (default_patch_size(size) // 8))


def compact(scene, quantum: int | None = None):
  """The planning state of ONE PatchScene at a quarter of its memory or less: background,
  patches and observed patches as uint8, and the patch side cut to what its objects need
  (``tight_patch_size`` in steps of ``quantum``, default ``patch_quantum``).

  Nothing planning computes changes, except that rotated patches' colours are rounded to
  the nearest of 256 levels (as the observation's own pixels are): the observed patches
  and the background hold uint8 pixels exactly, and the crop removes only empty pixels
  (of the patches, the observed patches and the hands).
  """
  h, w = scene.background.shape[:2]
  q = patch_quantum((h, w)) if quantum is None else int(quantum)
  u8 = scene._replace(background=jnp.asarray(_to_u8(scene.background)),
                      patches=_to_u8(scene.patches),
                      observed=None if scene.observed is None else _to_u8(scene.observed))
  p = tight_patch_size(u8.patches, u8.observed, q, scene.hands)
  u8 = resize_patches(u8, p)
  return u8._replace(patches=jnp.asarray(u8.patches),
                     observed=None if u8.observed is None else jnp.asarray(u8.observed))


def stack(scenes):
  """B PatchScenes -> one batched PatchScene (leading axis B on every field), their patches
  padded to the largest side among them (``resize_patches``)."""
  p = max(s.patches.shape[-2] for s in scenes)
  dtypes = {s.patches.dtype for s in scenes}
  if len(dtypes) > 1:
    raise ObservationError(f"stack: scenes mix patch dtypes {sorted(map(str, dtypes))}")
  return jax.tree.map(lambda *xs: jnp.stack(xs), *[resize_patches(s, p) for s in scenes])
