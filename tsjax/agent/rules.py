"""The failure rules of a closed-loop episode (paper §VI-B): an object off the workspace,
objects that collide and overlap.

The rules judge a simulated state (a ``tsjax.world.scene.Scene`` after a move), on the
objects' true shapes: ``body_points`` are the convex-hull points of an object's parts at
its full pose, so a round plate turned by 45° is off the table only where its rim is, not
where its footprint box's corner would be. ``off_workspace`` is the off-table rule of the
closed loop: both the failure that ends an episode and the episode's final
``out_of_workspace`` count are this rule.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from tsjax import geometry
from tsjax.world import physics
from tsjax.world.objects import part_points
from tsjax.world.scene import Scene

STACKED_Z = 0.01  # metres: a body origin this far above the table rests on something


class Failures(NamedTuple):
  """What breaks the paper's failure rules in a state (§VI-B)."""

  off: list[int]  # objects off the workspace
  overlapping: list[tuple[int, int]]  # pairs of interpenetrating bodies
  stacked: list[int]  # objects resting on another object instead of the table

  @property
  def overlap(self) -> bool:
    return bool(self.overlapping or self.stacked)


def body_points(obj) -> np.ndarray:
  """[K, 3] points whose convex hull bounds a placed object, in the table frame (the
  parts' hull points of ``tsjax.world.objects`` at the object's full pose)."""
  quat = obj.quat if obj.quat is not None else geometry.quat_from_yaw(obj.yaw)
  pts = np.concatenate([part_points(p) for p in obj.instance.parts])
  return pts @ geometry.quat_to_matrix(quat).T + np.array([obj.x, obj.y, obj.z])


def off_workspace(scene: Scene, tolerance: float = 0.0) -> list[int]:
  """Objects with a point more than ``tolerance`` outside the workspace (the scene's
  table_x × table_y), measured on the object's true shape, not its footprint box (a
  plate's box at 45° reaches 41 % further than the plate)."""
  (x0, x1), (y0, y1) = scene.table_x, scene.table_y
  out = []
  for i, obj in enumerate(scene.objects):
    p = body_points(obj)
    if (p[:, 0].min() < x0 - tolerance or p[:, 0].max() > x1 + tolerance
        or p[:, 1].min() < y0 - tolerance or p[:, 1].max() > y1 + tolerance):
      out.append(i)
  return out


def failures(scene: Scene, off_tolerance: float = 0.0, overlap_tolerance: float = 0.0
             ) -> Failures:
  """The state failure rules of the paper (§VI-B): objects off the workspace, objects that
  collide and overlap.

  An object is off when its shape leaves the workspace by more than ``off_tolerance``
  (``off_workspace``). Two objects overlap when their bodies interpenetrate by more than
  ``overlap_tolerance`` (``physics.overlapping_pairs`` with a negative margin), or when
  one was put on top of another (its origin ``STACKED_Z`` above the table). The
  tolerances absorb what the planner cannot see: it places masks on a pixel grid.
  """
  return Failures(off_workspace(scene, off_tolerance),
                  list(physics.overlapping_pairs(scene, margin=-overlap_tolerance)),
                  [i for i, o in enumerate(scene.objects) if o.z > STACKED_Z])
