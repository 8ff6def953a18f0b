"""Hand footprints: where each object's grasp puts the fingers, in its patches' frames.

A move is feasible only if the arm can grasp the object where it stands and its hand fits
where the object is placed. Once per observation, ``with_hands`` plans every object's grasp
with the low-level planner's own functions (``robot.grasps.plan_grasp_on`` on the
observation's segmentation and depth: the grasp ``robot.plan_pick_place`` starts from)
and rasterises, for every rotation bin r, the pixels of the patch of bin r that the hand
occupies at that grasp (``PatchScene.hands`` [N, R, P, P] bool):

* a jaw grasp (``centroid``, ``rim``, ``part``): both fingers, a finger's width across
  the closing direction, from the object's slice out to the pre-shaped opening plus a
  finger's thickness: what they pass through as they open at the place, the region
  ``robot.places.place_clearance`` checks (``robot.hand.finger_sweep``);
* a suction grasp: the cup's disc (``suction_radius``), on the object's own top;
* no feasible grasp (``strategy == "none"``): no pixel, and so no valid move
  (``validity.footprints`` with ``hands=True``).

The hand turns with the object: a patch pixel of bin r is a hand pixel when the point its
centre is sampled from in the observed image (``perception.bin_warp``, the patch's own map:
the same centre, the same angle; ``perception.source_points``), seen at the grasp point's
height, lies inside the hand's region in the table frame: the rotated region sampled at
the patch's pixel centres, as a renderer would draw it. The pixel under
each finger's centre (the cup's) is always a hand pixel, so a feasible grasp never has an
empty hand, however coarse the pixels. A hand reaching past the P×P patch grows the whole
scene's patch side (centred zero padding, ``planning_state.resize_patches``) until every
bin's hand fits: nothing is clipped.

Grasps are planned on the observation alone: in a predicted state deeper in the search
the others may have moved, but an object's grasp is the one planned where it was seen.
numpy, once per real step (not inside the search).
"""

from __future__ import annotations

import math

import numpy as np

from tsjax import camera, perception, planning_state
from tsjax.ellipse import fit_ellipse
from tsjax.robot.config import PlannerConfig
from tsjax.robot.depth import backproject
from tsjax.robot.grasps import plan_grasp_on
from tsjax.robot.hand import (FINGER_HALF_WIDTH, FINGER_THICKNESS, finger_opening,
                              finger_sweep, hand_frame)
from tsjax.robot.types import Grasp


def _axes(grasp: Grasp) -> tuple[np.ndarray, np.ndarray]:
  """(along, across) unit vectors [2] of a grasp's closing direction in the table frame."""
  t = math.radians(grasp.yaw_deg)
  return np.array([math.cos(t), math.sin(t)]), np.array([-math.sin(t), math.cos(t)])


def in_hand(d: np.ndarray, grasp: Grasp, config: PlannerConfig = PlannerConfig()
            ) -> np.ndarray:
  """[...] bool: which table offsets ``d`` [..., 2] from the grasp point the hand occupies
  (the fingers' sweep of a jaw grasp, the cup of a suction grasp; nothing without a
  grasp)."""
  if grasp.strategy == "none":
    return np.zeros(d.shape[:-1], bool)
  if grasp.strategy == "suction":
    return np.hypot(d[..., 0], d[..., 1]) <= config.suction_radius
  along, across = hand_frame(d, grasp.yaw_deg)
  return finger_sweep(along, across, grasp.width, config)


def hand_points(grasp: Grasp, config: PlannerConfig = PlannerConfig()
                ) -> tuple[np.ndarray, np.ndarray]:
  """(centres [K, 2], corners [Q, 2]) table (x, y): the centre of each finger's region
  (the cup's) and the corners of a box around the hand; both empty without a grasp."""
  g = np.array([grasp.x, grasp.y])
  if grasp.strategy == "none":
    return np.zeros((0, 2)), np.zeros((0, 2))
  if grasp.strategy == "suction":
    r = config.suction_radius
    return g[None], g + r * np.array([[-1, -1], [-1, 1], [1, -1], [1, 1]])
  eu, ev = _axes(grasp)
  inner, outer = grasp.width / 2.0, float(finger_opening(grasp.width, config)) / 2.0 \
      + FINGER_THICKNESS
  mid = (inner + outer) / 2.0
  centres = np.stack([g + mid * eu, g - mid * eu])
  corners = np.stack([g + s * outer * eu + t * FINGER_HALF_WIDTH * ev
                      for s in (-1, 1) for t in (-1, 1)])
  return centres, corners


def patch_side(grasp: Grasp, center: tuple[float, float], patch: int,
               size: tuple[int, int], config: PlannerConfig = PlannerConfig()) -> int:
  """The smallest side S >= P (S - P even) whose patches about ``center`` (the ellipse's,
  pixels) hold the hand of ``grasp`` in every rotation: 2ρ + 1 pixels and a pixel more,
  for the hand's farthest corner ρ pixels from the centre (a rotation keeps distances;
  the crop's whole-pixel shift and the pixel grid move a point by < 1)."""
  _, corners = hand_points(grasp, config)
  if corners.size == 0:
    return patch
  rows, cols = camera.project(corners[:, 0], corners[:, 1], grasp.z, size)
  rho = float(np.max(np.hypot(rows - center[0], cols - center[1])))
  side = max(patch, int(math.ceil(2.0 * rho + 1.0)) + 2)
  return side + (side - patch) % 2


def bin_hands(grasp: Grasp, e, num_bins: int, side: int, size: tuple[int, int],
              config: PlannerConfig = PlannerConfig()) -> np.ndarray:
  """[R, S, S] bool: the hand of ``grasp`` in the S×S patch of each rotation bin of the
  object whose ellipse is ``e`` (see the module's docstring)."""
  out = np.zeros((num_bins, side, side), bool)
  if grasp.strategy == "none":
    return out
  centres, _ = hand_points(grasp, config)
  crow, ccol = camera.project(centres[:, 0], centres[:, 1], grasp.z, size)
  for r in range(num_bins):
    m = perception.bin_warp(e, r, num_bins, side)
    sx, sy = perception.source_points(m, side)
    x, y = camera.pixel_to_table_at_height(sy + 0.5, sx + 0.5, grasp.z, size)
    out[r] = in_hand(np.stack([x - grasp.x, y - grasp.y], -1), grasp, config)
    # the pixels under the centres (OpenCV's frame: pixel centres at integers)
    pc = m @ np.stack([ccol - 0.5, crow - 0.5, np.ones_like(crow)])
    out[r, np.rint(pc[1]).astype(int), np.rint(pc[0]).astype(int)] = True
  return out


def object_hands(xy: np.ndarray, heights: np.ndarray, mask: np.ndarray, depth: np.ndarray,
                 num_bins: int, patch: int, config: PlannerConfig = PlannerConfig(),
                 depth_axis: bool = False) -> tuple[np.ndarray, Grasp]:
  """One object's hands [R, S, S] bool (S >= ``patch``, ``patch_side``) and its grasp.

  Args:
    xy, heights: ``robot.backproject`` of the depth image ([H, W_, 2], [H, W_]).
    mask: [H, W_] bool, the object's pixels (non-empty).
    depth: [H, W_] metres from the camera.
    num_bins: R.
    patch: P, the scene's patch side.
    config: the low-level planner's constants (the grasp, the opening, the cup).
    depth_axis: the patches turn about the footprint's ellipse (``perception.observe``'s
      ``depth``), else the mask's.
  """
  grasp = plan_grasp_on(xy, heights, mask, config)[0]
  e = fit_ellipse(mask, depth if depth_axis else None)
  side = patch_side(grasp, e.center, patch, mask.shape, config)
  return bin_hands(grasp, e, num_bins, side, mask.shape, config), grasp


def with_hands(scene, seg, depth, config: PlannerConfig = PlannerConfig(),
               depth_axis: bool = False):
  """The PatchScene of an observation with its ``hands`` [N, R, P', P'] bool, P' >= P
  (patches, observed patches and hands zero-padded about their centres when a hand needs
  more room, ``planning_state.resize_patches``).

  Args:
    scene: ``perception.observe(rgb, seg, ..., depth=depth if depth_axis else None)`` of
      the observation (or its ``compact`` form).
    seg: [H, W_] int segmentation (object i has id i + 1).
    depth: [H, W_] metres from the camera.
    config: the low-level planner's constants, as the executor plans with them.
    depth_axis: as ``scene`` was perceived.

  Raises:
    perception.ObservationError: seg and depth disagree with the scene's image.
  """
  import jax.numpy as jnp

  seg, depth = np.asarray(seg), np.asarray(depth, np.float64)
  size = tuple(scene.background.shape[:2])
  if seg.shape != size or depth.shape != size:
    raise perception.ObservationError(
        f"with_hands: seg {seg.shape} and depth {depth.shape} must be the image's {size}")
  n, r, p = scene.patches.shape[:3]
  xy, heights = backproject(depth)
  valid = np.asarray(scene.valid)
  per = [object_hands(xy, heights, seg == i + 1, depth, r, p, config, depth_axis)[0]
         if valid[i] else None for i in range(n)]
  side = max([p] + [h.shape[-1] for h in per if h is not None])
  hands = np.zeros((n, r, side, side), bool)
  for i, h in enumerate(per):
    if h is not None:
      k = (side - h.shape[-1]) // 2
      hands[i, :, k:side - k, k:side - k] = h
  return planning_state.resize_patches(scene, side)._replace(hands=jnp.asarray(hands))


def without(scene, objects):
  """``scene`` with no hand for ``objects`` (indices): like objects with no feasible grasp,
  they have no valid move (``validity.footprints`` with ``hands=True``). The closed loop
  uses it for objects the arm cannot move from where they stand (``Episode.stuck``)."""
  if not objects or scene.hands is None:
    return scene
  import jax.numpy as jnp

  rows = jnp.asarray(sorted(objects))
  return scene._replace(hands=jnp.asarray(scene.hands).at[rows].set(False))
