"""The off-table rule: where a placed object's true shape is, and whether it leaves the table.

``body_points`` are the convex-hull points of an object's parts at its full pose (tilt
included), in the table frame of ``tsjax.world.scene``; a round plate turned by 45° reaches
only as far as its rim, not as far as its footprint box's corner would (the box reaches up
to 41 % further). ``off_workspace`` is the one off-table rule of tsjax, measured on those
points: the scene specs (``tsjax.world.spec``), the evaluation scenarios
(``tsjax.scenarios``), the dataset's tidy arrangements (``tsjax.world.arrange``) and the
closed loop's failure rule (``tsjax.agent.rules``) all apply it, each with its tolerance.
"""

from __future__ import annotations

import numpy as np

from tsjax import geometry
from tsjax.world.scene import PlacedObject, Scene
from tsjax.world.shapes import part_points


def body_points(obj: PlacedObject) -> np.ndarray:
  """[K, 3] points whose convex hull bounds a placed object, in the table frame (the
  parts' hull points of ``tsjax.world.shapes`` at the object's full pose: its settled
  ``quat``, else the rotation about z by its ``yaw``)."""
  pts = np.concatenate([part_points(p) for p in obj.instance.parts])
  return pts @ geometry.quat_to_matrix(geometry.object_quat(obj)).T + np.array(
      [obj.x, obj.y, obj.z])


def leaves_table(points: np.ndarray, table_x: tuple[float, float],
                 table_y: tuple[float, float], tolerance: float = 0.0) -> bool:
  """Whether any of ``points`` [K, >=2] lies more than ``tolerance`` outside the table
  ``table_x`` × ``table_y`` (metres; a negative tolerance keeps that far inside)."""
  (x0, x1), (y0, y1) = table_x, table_y
  return bool(points[:, 0].min() < x0 - tolerance or points[:, 0].max() > x1 + tolerance
              or points[:, 1].min() < y0 - tolerance or points[:, 1].max() > y1 + tolerance)


def off_workspace(scene: Scene, tolerance: float = 0.0) -> list[int]:
  """Indices of the objects with a point more than ``tolerance`` outside the workspace
  (the scene's table_x × table_y), measured on each object's true shape
  (``body_points``), not its footprint box."""
  return [i for i, obj in enumerate(scene.objects)
          if leaves_table(body_points(obj), scene.table_x, scene.table_y, tolerance)]
