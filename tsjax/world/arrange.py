"""Tidy arrangements from templates, and the untidying sequences of the TTU dataset (§III).

``tidy_scene`` fills a template with object instances, augments it (distances scaled by
U(0.9, 1.1), the arrangement shifted by U(-0.15, 0.15) m in x and y -- narrowed to the
shifts that keep it on the table --, small yaw noise, instances of a category swapped), puts
``on`` objects on their support and settles the scene with physics; a draw that overlaps,
leaves the table or does not survive settling is thrown away and drawn again.

``untidy`` scatters a tidy scene s_T one object at a time into s_{T-1}, ..., s_1 and returns
the frames in tidying order with the moves that undo the scattering: move t takes s_t to
s_{t+1} by placing one object where it is in s_{t+1}.

Footprints are oriented rectangles (``Instance.footprint`` along the body axes, rotated by
the yaw) in the table frame of ``tsjax.camera``; a settled scene leaves the table by the
one off-table rule, on the objects' true shapes (``tsjax.world.bounds.off_workspace``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple, Sequence

import numpy as np

from tsjax.geometry import object_yaw, quat_from_yaw, wrap_deg
from tsjax.world import bounds, objects, physics
from tsjax.world.scene import PlacedObject, Scene
from tsjax.world.templates import Template

SCALE_RANGE = (0.9, 1.1)  # distances between the objects of a template are scaled by this
SHIFT_RANGE = 0.15  # the arrangement's centre moves by U(-SHIFT_RANGE, SHIFT_RANGE) in x, y
YAW_NOISE_DEG = 4.0  # tidy yaws get U(-YAW_NOISE_DEG, YAW_NOISE_DEG) of noise
TABLE_MARGIN = 0.01  # footprints keep this far inside the table edge, metres
GAP = 0.01  # smallest gap between two footprints on the table, metres
SETTLE_TOLERANCE = 0.02  # an object that physics moves further than this (m) fails a draw
ON_Z = 0.003  # an object whose origin is higher than this above the table rests on another


class ArrangeError(ValueError):
  """A template that cannot be arranged, or a scene that cannot be untidied."""


class Move(NamedTuple):
  """A tidying pick-and-place: object ``obj`` goes to (x, y) with yaw ``yaw`` (degrees)."""

  obj: int
  x: float
  y: float
  yaw: float


# ---------------------------------------------------------------------------------------
# 2-D footprint geometry.

def corners(obj: PlacedObject) -> np.ndarray:
  """The four corners [4, 2] (x, y) of an object's footprint rectangle on the table."""
  return np.array(_corners(obj))


class _Rect(NamedTuple):
  """A footprint rectangle ready for repeated overlap tests."""

  x: float
  y: float
  radius: float  # half the diagonal: the bounding circle
  corners: tuple[tuple[float, float], ...]
  axes: tuple[tuple[float, float], tuple[float, float]]


def _rect(obj: PlacedObject) -> _Rect:
  hl, hw = 0.5 * obj.instance.footprint[0], 0.5 * obj.instance.footprint[1]
  c, s = math.cos(math.radians(obj.yaw)), math.sin(math.radians(obj.yaw))
  corners = tuple((obj.x + c * u - s * v, obj.y + s * u + c * v)
                  for u, v in ((hl, hw), (hl, -hw), (-hl, -hw), (-hl, hw)))
  return _Rect(obj.x, obj.y, math.hypot(hl, hw), corners, ((c, s), (-s, c)))


def _corners(obj: PlacedObject) -> tuple[tuple[float, float], ...]:
  return _rect(obj).corners


def _rects_overlap(a: _Rect, b: _Rect, gap: float) -> bool:
  if math.hypot(a.x - b.x, a.y - b.y) >= a.radius + b.radius + gap:
    return False  # the bounding circles are apart
  for ax, ay in a.axes + b.axes:
    pa = [x * ax + y * ay for x, y in a.corners]
    pb = [x * ax + y * ay for x, y in b.corners]
    if max(pa) + gap <= min(pb) or max(pb) + gap <= min(pa):
      return False
  return True


def footprints_overlap(a: PlacedObject, b: PlacedObject, gap: float = 0.0) -> bool:
  """Whether two footprint rectangles come closer than ``gap`` (separating-axis test)."""
  return _rects_overlap(_rect(a), _rect(b), gap)


def inside_table(obj: PlacedObject, table_x: Sequence[float], table_y: Sequence[float],
                 margin: float = 0.0) -> bool:
  """Whether the whole footprint lies on the table, ``margin`` inside its edges."""
  c = _corners(obj)
  xs, ys = [p[0] for p in c], [p[1] for p in c]
  return (min(xs) >= table_x[0] + margin and max(xs) <= table_x[1] - margin
          and min(ys) >= table_y[0] + margin and max(ys) <= table_y[1] - margin)


def _contains(support: PlacedObject, x: float, y: float) -> bool:
  c, s = math.cos(math.radians(support.yaw)), math.sin(math.radians(support.yaw))
  dx, dy = x - support.x, y - support.y
  u, v = c * dx + s * dy, -s * dx + c * dy
  return (abs(u) <= 0.5 * support.instance.footprint[0] + 1e-6
          and abs(v) <= 0.5 * support.instance.footprint[1] + 1e-6)


def supports(scene: Scene) -> list[int]:
  """For every object, the index of the object it rests on (-1 = the table).

  An object rests on another when its origin is above the table and over the other's
  footprint; of several such objects, the one whose top is nearest below it.
  """
  out = []
  for i, o in enumerate(scene.objects):
    best, best_d = -1, math.inf
    if o.z > ON_Z:
      for j, p in enumerate(scene.objects):
        if j != i and p.z < o.z and _contains(p, o.x, o.y):
          d = abs(o.z - (p.z + p.instance.height))
          if d < best_d:
            best, best_d = j, d
    out.append(best)
  return out


def _chain(i: int, sup: Sequence[int]) -> set[int]:
  out, j = set(), sup[i]
  while j >= 0 and j not in out:
    out.add(j)
    j = sup[j]
  return out


def overlapping(scene: Scene, sup: Sequence[int] | None = None, gap: float = 0.0
                ) -> list[tuple[int, int]]:
  """Pairs (i, j), i < j, whose footprints overlap, except an object and what it rests on."""
  objs = scene.objects
  sup = supports(scene) if sup is None else sup
  pairs = []
  for i in range(len(objs)):
    for j in range(i + 1, len(objs)):
      if j in _chain(i, sup) or i in _chain(j, sup):
        continue
      if footprints_overlap(objs[i], objs[j], gap):
        pairs.append((i, j))
  return pairs


# ---------------------------------------------------------------------------------------
# Tidy scenes.

def _instance_split(split: str) -> str:
  if split == "train":
    return "train"
  if split in ("val", "unseen"):
    return "unseen"
  raise ArrangeError(f"unknown split {split!r}; expected train or val")


def _draw_instances(rng: np.random.Generator, template: Template, split: str):
  pool = _instance_split(split)
  insts = []
  for cat in template.categories:
    try:
      insts.append(objects.sample_instance(rng, cat, pool))
    except objects.ObjectKitError:  # a category with no instance in this split
      insts.append(objects.sample_instance(rng, cat, "any"))
  # swap instances within a category: the slots of one category take them in a random order
  # (categories in order of first appearance: a set's order of strings changes with
  # PYTHONHASHSEED, and so would the draws)
  for cat in dict.fromkeys(template.categories):
    idx = [k for k, c in enumerate(template.categories) if c == cat]
    if len(idx) > 1:
      order = rng.permutation(len(idx))
      chosen = [insts[idx[k]] for k in order]
      for k, inst in zip(idx, chosen):
        insts[k] = inst
  return insts


def _shift_range(objs: list[PlacedObject], lo: float, hi: float, axis: int
                 ) -> tuple[float, float]:
  c = [p[axis] for o in objs for p in _corners(o)]
  return max(-SHIFT_RANGE, lo + TABLE_MARGIN - min(c)), min(SHIFT_RANGE,
                                                            hi - TABLE_MARGIN - max(c))


def place_template(rng: np.random.Generator, template: Template, split: str = "train",
                   table_x=(-0.3, 0.3), table_y=(-0.4, 0.4)) -> Scene | None:
  """One augmented draw of a template before physics, or None if it overlaps or does not fit.

  Consumes, in order: one instance draw per object, the within-category swaps, the scale,
  the yaw noise (one per object) and the shift (x then y).
  """
  insts = _draw_instances(rng, template, split)
  scale = float(rng.uniform(*SCALE_RANGE))
  noise = rng.uniform(-YAW_NOISE_DEG, YAW_NOISE_DEG, size=len(insts))
  placed: list[PlacedObject] = []
  for k, (slot, inst) in enumerate(zip(template.layout, insts)):
    if slot.support >= 0:
      base = placed[slot.support]
      x, y, z = base.x, base.y, base.z + base.instance.height
    else:
      x, y, z = slot.x * scale, slot.y * scale, 0.0
    placed.append(PlacedObject(inst, x, y, float(wrap_deg(slot.yaw + float(noise[k]))), z))
  sx = _shift_range(placed, *table_x, 0)
  sy = _shift_range(placed, *table_y, 1)
  u = rng.uniform(0.0, 1.0, size=2)
  if sx[0] > sx[1] or sy[0] > sy[1]:
    return None
  dx, dy = sx[0] + u[0] * (sx[1] - sx[0]), sy[0] + u[1] * (sy[1] - sy[0])
  placed = [dataclasses.replace(o, x=o.x + dx, y=o.y + dy) for o in placed]
  scene = Scene(template.environment, tuple(placed), tuple(table_x), tuple(table_y))
  sup = [s.support for s in template.layout]
  if overlapping(scene, sup, GAP * 0.5):
    return None
  if not all(inside_table(o, table_x, table_y, TABLE_MARGIN) for o, s in zip(placed, sup)
             if s < 0):
    return None
  return scene


def _settled_ok(before: Scene, after: Scene, sup: Sequence[int]) -> bool:
  if bounds.off_workspace(after):
    return False
  for o, p, s in zip(before.objects, after.objects, sup):
    if math.hypot(o.x - p.x, o.y - p.y) > SETTLE_TOLERANCE:
      return False
    if s >= 0 and p.z < ON_Z:
      return False  # fell off its support
  return True


def tidy_scene(rng: np.random.Generator, template: Template, split: str = "train",
               max_tries: int = 100, settle: bool = True, world=None) -> Scene:
  """A tidy scene s_T from a template (paper §III): instances of the template's categories
  (unseen instances for the "val" split), augmented, settled with physics.

  Args:
    rng: consumed by ``place_template`` once per draw.
    template: what to arrange.
    split: "train" (seen instances) or "val" (unseen ones).
    max_tries: draws before giving up.
    settle: drop and settle the objects with physics (else poses are as placed, z = the
      support's height).
    world: a ``physics.World`` to settle in (default: the process-wide one). A fresh world
      per batch of scenes makes the results independent of what was settled before.

  Returns:
    The scene, objects in the template's order.
  Raises:
    ArrangeError: when no draw of ``max_tries`` fits on the table without overlaps.
  """
  sup = [s.support for s in template.layout]
  settle_fn = physics.settle if world is None else world.settle
  for _ in range(max_tries):
    scene = place_template(rng, template, split)
    if scene is None:
      continue
    if not settle:
      return scene
    settled = settle_fn(scene)
    if _settled_ok(scene, settled, sup):
      return settled
  raise ArrangeError(f"template {template.id} could not be arranged in {max_tries} draws")


# ---------------------------------------------------------------------------------------
# Untidying.

def random_pose(rng: np.random.Generator, scene: Scene, i: int, max_tries: int = 100
                ) -> PlacedObject | None:
  """Object i of the scene at a random collision-free pose on the table, resting on it: yaw
  uniform in [-180, 180), then (x, y) uniform over the positions where the turned footprint
  lies ``TABLE_MARGIN`` inside the table edges; None if ``max_tries`` draws all collide.
  Consumes one draw of three uniforms per try."""
  o = scene.objects[i]
  (x0, x1), (y0, y1) = scene.table_x, scene.table_y
  hl, hw = 0.5 * o.instance.footprint[0], 0.5 * o.instance.footprint[1]
  others = [_rect(p) for j, p in enumerate(scene.objects) if j != i]
  for _ in range(max_tries):
    u = rng.uniform(0.0, 1.0, size=3)
    yaw = -180.0 + 360.0 * float(u[2])
    c, s = abs(math.cos(math.radians(yaw))), abs(math.sin(math.radians(yaw)))
    ex, ey = hl * c + hw * s, hl * s + hw * c  # half extents of the turned footprint
    room_x = x1 - x0 - 2 * (TABLE_MARGIN + ex)
    room_y = y1 - y0 - 2 * (TABLE_MARGIN + ey)
    if room_x < 0 or room_y < 0:
      continue
    x = x0 + TABLE_MARGIN + ex + float(u[0]) * room_x
    y = y0 + TABLE_MARGIN + ey + float(u[1]) * room_y
    cand = PlacedObject(o.instance, x, y, yaw, 0.0, quat_from_yaw(yaw))
    rect = _rect(cand)
    if any(_rects_overlap(rect, p, GAP) for p in others):
      continue
    return cand
  return None


def untidy(rng: np.random.Generator, tidy: Scene, T: int = 5, max_tries: int = 100
           ) -> tuple[list[Scene], list[Move]]:
  """Scatter a tidy scene into a tidying trajectory (paper §III).

  From s_T = ``tidy``, one random object at a time (each at most once while any is left,
  never one that carries another) goes to a random collision-free pose, giving s_{T-1}, ...,
  s_1.

  Returns:
    scenes: [s_1, ..., s_T] in tidying order (s_T is ``tidy``).
    moves: [m_1, ..., m_{T-1}]; m_t takes s_t to s_{t+1}: object m_t.obj placed at its pose
      in s_{t+1} (x, y metres, yaw degrees).
  Raises:
    ArrangeError: if T < 2 or no object can be moved.
  """
  if T < 2:
    raise ArrangeError(f"a trajectory needs T >= 2 frames, got {T}")
  sup = supports(tidy)
  scene = tidy
  backwards, moves = [tidy], []
  moved: set[int] = set()
  for _ in range(T - 1):
    free = [i for i in range(len(scene.objects)) if i not in sup]
    fresh = [i for i in free if i not in moved]
    stale = [i for i in free if i in moved]
    new = None
    for pool in (fresh, stale):  # objects not moved yet first
      while pool and new is None:
        i = pool.pop(int(rng.integers(len(pool))))
        new = random_pose(rng, scene, i, max_tries)
      if new is not None:
        break
    if new is None:
      raise ArrangeError("untidy: no object of the scene can be moved to a free pose")
    old = scene.objects[i]
    moves.append(Move(i, float(old.x), float(old.y), object_yaw(old)))
    objs = list(scene.objects)
    objs[i] = new
    scene = dataclasses.replace(scene, objects=tuple(objs))
    sup = list(sup)
    sup[i] = -1
    moved.add(i)
    backwards.append(scene)
  return backwards[::-1], moves[::-1]


def reorder(scene: Scene, order: Sequence[int]) -> Scene:
  """The scene with its objects in the given order (object k is old object order[k])."""
  return dataclasses.replace(scene, objects=tuple(scene.objects[k] for k in order))
