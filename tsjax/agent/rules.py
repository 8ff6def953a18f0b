"""The failure rules of a closed-loop episode (paper §VI-B): an object off the workspace,
objects that collide and overlap.

The rules judge a simulated state (a ``tsjax.world.scene.Scene`` after a move), on the
objects' true shapes. An object is off the workspace by the one off-table rule of tsjax,
``tsjax.world.bounds.off_workspace`` (the convex-hull points of its parts at its full pose,
so a round plate turned by 45° is off the table only where its rim is, not where its
footprint box's corner would be), here with the closed loop's tolerance: both the failure
that ends an episode and the episode's final ``out_of_workspace`` count are this rule.
"""

from __future__ import annotations

from typing import NamedTuple

from tsjax.world import physics
from tsjax.world.bounds import off_workspace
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
