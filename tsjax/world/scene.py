"""Plain-data description of a tabletop scene, shared by the object kit, the arrangement
code, both renderers, the scene-spec loader and the robot.

An object instance is a rigid body made of primitive ``Part``s in its own frame (origin at
the centre of its footprint on the table, z up, the long axis of its footprint along +x).
A scene is a list of placed instances; poses are in the table frame of
``tsjax.camera`` (z = 0 is the table surface).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

PartKind = Literal["box", "cylinder", "sphere", "capsule", "mesh"]


@dataclasses.dataclass(frozen=True)
class Part:
  """One primitive of a body, in the body frame.

  size: box -> half extents (hx, hy, hz); cylinder/capsule -> (radius, half_length);
  sphere -> (radius,); mesh -> () and ``vertices`` holds a convex hull's points.
  """

  kind: PartKind
  size: tuple[float, ...]
  pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
  quat: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)  # (x, y, z, w)
  rgba: tuple[float, float, float, float] = (0.5, 0.5, 0.5, 1.0)
  vertices: tuple[tuple[float, float, float], ...] = ()


@dataclasses.dataclass(frozen=True)
class Instance:
  """A concrete object: one draw of a category's parametric generator."""

  category: str  # lowercase noun, e.g. "mug", "can_drink"
  instance_id: int  # index within the category's fixed list of instances
  parts: tuple[Part, ...]
  mass: float  # kg
  footprint: tuple[float, float]  # (length along body x, width along body y), metres
  height: float  # metres
  unseen: bool = False  # held out of training (validation and the Mixed evaluation)


@dataclasses.dataclass(frozen=True)
class PlacedObject:
  """An instance at a pose in the table frame."""

  instance: Instance
  x: float  # metres
  y: float  # metres
  yaw: float  # degrees, rotation about z of the body frame
  z: float = 0.0  # metres of the body origin above the table (0 = resting on it)
  quat: tuple[float, float, float, float] | None = None  # full orientation after physics


@dataclasses.dataclass(frozen=True)
class Scene:
  environment: str  # "coffee" | "dining" | "office" | "bathroom" | "mixed"
  objects: tuple[PlacedObject, ...]
  table_x: tuple[float, float] = (-0.3, 0.3)
  table_y: tuple[float, float] = (-0.4, 0.4)
