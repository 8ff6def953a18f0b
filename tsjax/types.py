"""Pytrees shared across tsjax, and the dimension letters used in every shape comment.

Dimension letters (used in docstrings and trailing ``# [..]`` comments):
  B  batch of scenes / trees
  M  nodes per tree (M = K + 1; node i is created by simulation i)
  K  simulations per search
  C  candidate actions per node
  W  leaves expanded per tree per simulation step
  N  objects in a scene (padded to a configured maximum; ``valid`` marks real ones)
  T  frames per trajectory (T = 5 in the TTU dataset)
  H, W_  image height and width in pixels (``W_`` where it would clash with W)
  Hg, Wg placement grid rows and columns
  R  rotation bins (bin r puts the object's ellipse major axis at r * 180 / R degrees
     from the table's x axis)
  P  side of a square object patch in pixels
"""

from __future__ import annotations

from typing import NamedTuple

import jax

Array = jax.Array

ROOT = 0  # index of the root node in a preallocated tree
UNEXPANDED = -1  # child_index of a candidate action that has no node yet
TABLE_ID = 0  # segmentation id of the table; object i (0-based) has id i + 1
BACKGROUND_ID = -1  # segmentation id of pixels that hit no body
AS_OBSERVED = -1  # rotation bin of an object still where it was observed (not moved yet)


class PatchScene(NamedTuple):
  """What planning needs of one observation; built once per real step.

  A planning state is only ``poses``; an image is ``dynamics.composite(scene, poses)``.
  An object whose bin is ``AS_OBSERVED`` has not been moved: it is drawn from ``observed``
  at ``origin``, exactly where and how the camera saw it (its row and column still name
  the cell of its centroid). Scenes made without an observation (``observed`` None) have
  only cell poses. ``hands`` (``tsjax.hands``, when the search checks the hand) are the
  pixels the fingers (or the suction cup) of each object's grasp occupy, in the frame of
  its patch of bin r; an object with no feasible grasp has a hand of no pixel.
  """

  background: Array  # [H, W_, 3] float32 in [0, 1], the table with every object removed
  patches: Array  # [N, R, P, P, 4] float32 RGBA, patch of object n pre-rotated to bin r
  valid: Array  # [N] bool, real objects (the rest is padding)
  poses: Array  # [N, 3] int32 (grid row, grid col, rotation bin or AS_OBSERVED)
  observed: Array | None = None  # [N, P, P, 4] float32 RGBA, object n as observed (unrotated)
  origin: Array | None = None  # [N, 2] int32 top-left pixel (row, col) of ``observed``
  hands: Array | None = None  # [N, R, P, P] bool, object n's grasp footprint in bin r


class Action(NamedTuple):
  """A high-level pick-and-place action on the placement grid (paper §V-B)."""

  obj: Array  # [] int32 object index
  row: Array  # [] int32 grid row of the place position
  col: Array  # [] int32 grid column of the place position
  rot: Array  # [] int32 rotation bin
