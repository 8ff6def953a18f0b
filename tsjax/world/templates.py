"""Spatial-relation templates of tidy arrangements, per environment (paper §III).

A template is a set of spatial relations among the objects of a combination, drawn from
{on, under, left, right, front, behind, left-front, left-behind, right-front, right-behind},
with distances, and each object's orientation (long axis along table x or y). Every template
also carries one realised layout (relative position, yaw and support of each object) that
fits on the default 0.6 x 0.8 m table; ``tsjax.world.arrange`` augments it into tidy scenes.

Table frame (``tsjax.camera``): "left" is +y and "front" is -x, so "behind" is +x.

The templates are built deterministically from per-environment rules written as short
recipes (``tsjax.world.recipes``): each object is placed relative to an earlier one ("fork
left of the plate at 0.17 m", "bowl on the plate"); a distance is raised to the smallest
one that keeps the objects' footprints (the largest instance of each category, plus a gap)
apart. The relations are then read off the realised layout, so the two always agree. About
1 in 7 templates of each environment is held out as the "val" split.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Callable

from tsjax import names
from tsjax.world.recipes import CLOSE, RULES, Entry

RELATIONS = ("on", "under", "left", "right", "front", "behind", "left-front",
             "left-behind", "right-front", "right-behind")
SPLITS = ("train", "val")

# Unit direction (dx, dy) of "a REL b" in the table frame: left = +y, behind = +x.
_S = math.sqrt(0.5)
DIRECTIONS = {
    "left": (0.0, 1.0), "right": (0.0, -1.0), "front": (-1.0, 0.0), "behind": (1.0, 0.0),
    "left-front": (-_S, _S), "left-behind": (_S, _S),
    "right-front": (-_S, -_S), "right-behind": (_S, -_S),
}
_INVERSE = {"on": "under", "under": "on", "left": "right", "right": "left",
            "front": "behind", "behind": "front", "left-front": "right-behind",
            "right-behind": "left-front", "left-behind": "right-front",
            "right-front": "left-behind"}

TABLE_HALF = (0.3, 0.4)  # half extents of the default table along x and y, metres
FIT_MARGIN = 0.02  # a layout's footprint box keeps this far from the table edge, metres
GAP = 0.035  # smallest gap between two footprints of a layout, metres
DEFAULT_DISTANCE = 0.17  # centre distance of neighbours when a recipe names none, metres
VAL_EVERY = 7  # template k of an environment is "val" when k % VAL_EVERY == VAL_OFFSET
VAL_OFFSET = 3


class TemplateError(ValueError):
  """A template recipe that cannot be realised (unknown relation, does not fit, ...)."""


@dataclasses.dataclass(frozen=True)
class Relation:
  """``a`` is ``kind`` of ``b`` (object indices of the template), centres ``distance`` apart."""

  kind: str
  a: int
  b: int
  distance: float  # metres between the footprint centres (0 for on/under)


@dataclasses.dataclass(frozen=True)
class Slot:
  """One object of a template's realised layout, relative to the layout's centre."""

  category: str
  x: float  # metres
  y: float  # metres
  yaw: float  # degrees: 0 puts the long axis along table x, 90 along table y
  support: int = -1  # index of the object this one rests on; -1 = the table


@dataclasses.dataclass(frozen=True)
class Template:
  id: str  # e.g. "dining_007"
  index: int  # position in ``all_templates()``; stored in the dataset's ``template`` array
  environment: str
  categories: tuple[str, ...]
  relations: tuple[Relation, ...]
  layout: tuple[Slot, ...]
  split: str  # "train" | "val"

  @property
  def num_objects(self) -> int:
    return len(self.categories)

  def to_json(self) -> dict:
    """JSON-able description (for the dataset manifest)."""
    return {
        "id": self.id, "index": self.index, "environment": self.environment,
        "split": self.split, "categories": list(self.categories),
        "relations": [[r.kind, r.a, r.b, round(r.distance, 4)] for r in self.relations],
        "layout": [{"category": s.category, "x": round(s.x, 4), "y": round(s.y, 4),
                    "yaw": s.yaw, "support": s.support} for s in self.layout],
    }


def inverse(kind: str) -> str:
  """The relation of b to a when a is ``kind`` of b ("left" -> "right", "on" -> "under")."""
  return _INVERSE[kind]


def _half_extent(footprint: tuple[float, float], yaw: float) -> tuple[float, float]:
  """Half extents along table (x, y) of a footprint (length along body x, width) at yaw."""
  length, width = footprint
  c, s = abs(math.cos(math.radians(yaw))), abs(math.sin(math.radians(yaw)))
  return 0.5 * (length * c + width * s), 0.5 * (length * s + width * c)


def _boxes_overlap(p, e, q, f, gap: float) -> bool:
  return (abs(p[0] - q[0]) < e[0] + f[0] + gap - 1e-9
          and abs(p[1] - q[1]) < e[1] + f[1] + gap - 1e-9)


def _resting_on(i: int, supports: list[int]) -> set[int]:
  """Every object below object i in its chain of supports."""
  out, j = set(), supports[i]
  while j >= 0:
    out.add(j)
    j = supports[j]
  return out


def realise(recipe: list[Entry], footprint: Callable[[str], tuple[float, float]]
            ) -> tuple[Slot, ...]:
  """Turn a recipe into a layout centred on its footprint box.

  Args:
    recipe: entries (category, relation, reference index, distance, yaw).
    footprint: category -> (length, width) in metres of its largest instance.

  Raises:
    TemplateError: unknown relation, a reference to a later entry, or a layout that does
      not fit on the table.
  """
  pos: list[tuple[float, float]] = []
  ext: list[tuple[float, float]] = []
  supports: list[int] = []
  yaws: list[float] = []
  for k, (cat, rel, ref, dist, yaw) in enumerate(recipe):
    e = _half_extent(footprint(cat), yaw)
    if k == 0:
      p, support = (0.0, 0.0), -1
    elif not 0 <= ref < k:
      raise TemplateError(f"recipe entry {k} ({cat}) refers to entry {ref}")
    elif rel == "on":
      p, support = pos[ref], ref
    elif rel in DIRECTIONS:
      d = DIRECTIONS[rel]
      support = -1
      need = [(ext[ref][a] + e[a] + GAP) / abs(d[a]) for a in (0, 1) if abs(d[a]) > 1e-9]
      t = max(dist or DEFAULT_DISTANCE, min(need))
      while True:
        p = (pos[ref][0] + t * d[0], pos[ref][1] + t * d[1])
        clash = any(_boxes_overlap(p, e, pos[j], ext[j], GAP) for j in range(k))
        if not clash:
          break
        t += 0.005
    else:
      raise TemplateError(f"recipe entry {k} ({cat}) has unknown relation {rel!r}")
    pos.append(p)
    ext.append(e)
    supports.append(support)
    yaws.append(float(yaw))
  xmin = min(p[0] - e[0] for p, e in zip(pos, ext))
  xmax = max(p[0] + e[0] for p, e in zip(pos, ext))
  ymin = min(p[1] - e[1] for p, e in zip(pos, ext))
  ymax = max(p[1] + e[1] for p, e in zip(pos, ext))
  if (xmax - xmin > 2 * (TABLE_HALF[0] - FIT_MARGIN)
      or ymax - ymin > 2 * (TABLE_HALF[1] - FIT_MARGIN)):
    raise TemplateError(f"layout of {[r[0] for r in recipe]} is {xmax - xmin:.2f} x "
                        f"{ymax - ymin:.2f} m and does not fit on the table")
  cx, cy = 0.5 * (xmin + xmax), 0.5 * (ymin + ymax)
  return tuple(Slot(r[0], round(p[0] - cx, 4), round(p[1] - cy, 4), y, s)
               for r, p, y, s in zip(recipe, pos, yaws, supports))


def relation_of(layout: tuple[Slot, ...], a: int, b: int) -> Relation:
  """The relation of object a to object b read off a layout (8 sectors of 45 degrees)."""
  supports = [s.support for s in layout]
  if b in _resting_on(a, supports):
    return Relation("on", a, b, 0.0)
  if a in _resting_on(b, supports):
    return Relation("under", a, b, 0.0)
  dx, dy = layout[a].x - layout[b].x, layout[a].y - layout[b].y
  angle = math.degrees(math.atan2(dy, dx))  # 0 = behind (+x), 90 = left (+y)
  sector = int(math.floor((angle + 22.5) / 45.0)) % 8
  kind = ("behind", "left-behind", "left", "left-front", "front", "right-front", "right",
          "right-behind")[sector]
  return Relation(kind, a, b, round(math.hypot(dx, dy), 4))


def relations_of(layout: tuple[Slot, ...]) -> tuple[Relation, ...]:
  """One relation for every pair of a layout: "a on b" for a stacked pair, else a's relation
  to b for a < b."""
  n = len(layout)
  out = []
  for a in range(n):
    for b in range(a + 1, n):
      r = relation_of(layout, a, b)
      out.append(relation_of(layout, b, a) if r.kind == "under" else r)
  return tuple(out)


def _realise_or_pack(recipe, footprint) -> tuple[Slot, ...] | None:
  """``realise``, retried with every distance as tight as the footprints allow; None if even
  that does not fit."""
  try:
    return realise(recipe, footprint)
  except TemplateError:
    pass
  try:
    return realise([(c, rel, ref, CLOSE, y) for c, rel, ref, _, y in recipe], footprint)
  except TemplateError:
    return None


def build_templates(footprint: Callable[[str], tuple[float, float]]) -> tuple[Template, ...]:
  """Every environment's templates realised with the given category footprints.

  Template ``{env}_{k:03d}`` comes from recipe k of the environment's rules; a recipe whose
  layout cannot fit on the table even packed tight is left out (its id is then unused).
  """
  out = []
  for env in names.BASE_ENVIRONMENTS:
    for k, recipe in enumerate(RULES[env]()):
      layout = _realise_or_pack(recipe, footprint)
      if layout is None:
        continue  # the kit's largest instances cannot fit this recipe on the table
      out.append(Template(
          id=f"{env}_{k:03d}", index=len(out), environment=env,
          categories=tuple(s.category for s in layout), relations=relations_of(layout),
          layout=layout, split="val" if k % VAL_EVERY == VAL_OFFSET else "train"))
  return tuple(out)


def category_footprint(category: str) -> tuple[float, float]:
  """(length, width) in metres covering every instance of a category of the object kit."""
  from tsjax.world import objects  # pylint: disable=import-outside-toplevel
  insts = objects.instances(category)
  return (max(i.footprint[0] for i in insts), max(i.footprint[1] for i in insts))


@functools.lru_cache(maxsize=1)
def all_templates() -> tuple[Template, ...]:
  """All templates of the four environments, in a fixed order (``Template.index``)."""
  return build_templates(category_footprint)


def templates_for(environment: str, split: str = "all") -> tuple[Template, ...]:
  """The templates of one environment ("train", "val" or "all" of them)."""
  if environment not in names.BASE_ENVIRONMENTS:
    raise TemplateError(f"unknown environment {environment!r}; expected one of "
                        f"{', '.join(names.BASE_ENVIRONMENTS)}")
  if split not in ("train", "val", "all"):
    raise TemplateError(f"unknown split {split!r}; expected train, val or all")
  return tuple(t for t in all_templates()
               if t.environment == environment and split in ("all", t.split))


def get_template(key: int | str) -> Template:
  """A template by index or id."""
  ts = all_templates()
  if isinstance(key, int):
    if not 0 <= key < len(ts):
      raise TemplateError(f"template index {key} out of range 0..{len(ts) - 1}")
    return ts[key]
  for t in ts:
    if t.id == key:
      return t
  raise TemplateError(f"unknown template id {key!r}")
