"""Spatial-relation templates of tidy arrangements, per environment (paper §III).

A template is a set of spatial relations among the objects of a combination, drawn from
{on, under, left, right, front, behind, left-front, left-behind, right-front, right-behind},
with distances, and each object's orientation (long axis along table x or y). Every template
also carries one realised layout (relative position, yaw and support of each object) that
fits on the default 0.6 x 0.8 m table; ``tsjax.world.arrange`` augments it into tidy scenes.

Table frame (``tsjax.camera``): "left" is +y and "front" is -x, so "behind" is +x.

The templates are built deterministically from per-environment rules written as short
recipes: each object is placed relative to an earlier one ("fork left of the plate at
0.17 m", "bowl on the plate"); a distance is raised to the smallest one that keeps the
objects' footprints (the largest instance of each category, plus a gap) apart. The
relations are then read off the realised layout, so the two always agree. About 1 in 7
templates of each environment is held out as the "val" split.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Callable, Iterable

from tsjax import names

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
_MIRROR = {"left": "right", "right": "left", "left-front": "right-front",
           "right-front": "left-front", "left-behind": "right-behind",
           "right-behind": "left-behind"}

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


# ---------------------------------------------------------------------------------------
# Recipes. An entry is (category, relation, reference entry, distance, yaw): the object
# goes ``relation`` of the earlier entry ``ref`` (or on it), its centre ``distance`` away;
# the first entry of a recipe sits at the origin. A distance of None or 0 means
# DEFAULT_DISTANCE; any distance is raised until the footprints keep a GAP apart, so
# ``CLOSE`` means "right beside it".

Entry = tuple  # (category, relation | None, ref, distance | None, yaw)
CLOSE = 0.01


def _e(cat: str, rel: str | None = None, ref: int = 0, dist: float | None = None,
       yaw: float = 0.0) -> Entry:
  return (cat, rel, ref, dist, yaw)


def _group(first: str, *rest: tuple, yaw: float = 0.0) -> list[Entry]:
  """A small group: ``first`` at the origin, then (category, relation, ref[, dist[, yaw]])."""
  return [_e(first, yaw=yaw)] + [_e(*r) for r in rest]


def _row(cats: Iterable[str], rel: str = "right", dist: float | None = None,
         yaw: float = 0.0) -> list[Entry]:
  """A row of objects, each ``rel`` of the one before."""
  cats = list(cats)
  return [_e(cats[0], yaw=yaw)] + [_e(c, rel, k, dist, yaw) for k, c in enumerate(cats[1:])]


def _join(a: list[Entry], b: list[Entry], rel: str, ref: int = 0,
          dist: float | None = None) -> list[Entry]:
  """Recipe ``a`` followed by group ``b``, whose first object goes ``rel`` of a's ``ref``."""
  n = len(a)
  head = b[0]
  out = list(a) + [(head[0], rel, ref, dist, head[4])]
  out += [(c, r, k + n, d, y) for c, r, k, d, y in b[1:]]
  return out


def _centred_row(cats: list[str], dist: float | None = None) -> list[Entry]:
  """A row whose middle object (of an odd count; the right-middle of an even one) comes
  first, so that joining the row to something centres it there."""
  mid = len(cats) // 2
  out = [_e(cats[mid])]
  for k in range(mid - 1, -1, -1):  # leftwards from the middle
    out.append(_e(cats[k], "left", len(out) - 1 if k < mid - 1 else 0, dist))
  first_right = True
  for k in range(mid + 1, len(cats)):
    out.append(_e(cats[k], "right", 0 if first_right else len(out) - 1, dist))
    first_right = False
  return out


def _mirror(recipe: list[Entry]) -> list[Entry]:
  """Left <-> right (a left-handed place setting from a right-handed one)."""
  return [(c, _MIRROR.get(rel, rel), ref, d, y) for c, rel, ref, d, y in recipe]


def _turn(recipe: list[Entry], cats: set[str], yaw: float = 90.0) -> list[Entry]:
  """The same recipe with the objects of ``cats`` turned to ``yaw``."""
  return [(c, rel, ref, d, yaw if c in cats else y) for c, rel, ref, d, y in recipe]


def _dining() -> list[list[Entry]]:
  """Place settings (fork left ~0.17 m, knife right ~0.2 m, or both utensils left; bowl or
  fruit on the plate) with drinks right-behind or behind the plate, and serving groups."""
  plate_fork = [_e("plate"), _e("fork", "left", 0, 0.17)]
  settings = [
      plate_fork + [_e("knife", "right", 0, 0.20)],
      plate_fork + [_e("knife", "left", 1, CLOSE)],
      plate_fork + [_e("knife", "right", 0, 0.20), _e("bowl", "on", 0)],
      plate_fork + [_e("knife", "right", 0, 0.20), _e("fruit", "on", 0)],
      plate_fork + [_e("knife", "right", 0, 0.20), _e("spoon", "right", 2, CLOSE)],
      plate_fork + [_e("fork", "left", 1, CLOSE), _e("knife", "right", 0, 0.20)],
      plate_fork + [_e("knife", "right", 0, 0.20), _e("knife", "right", 2, CLOSE)],
      plate_fork + [_e("knife", "left", 1, CLOSE), _e("bowl", "on", 0)],
  ]
  drinks = [
      _group("glass"), _group("cup"), _row(["glass", "glass"]), _row(["glass", "cup"]),
      _group("can_drink"), _row(["pitcher", "glass"]),
  ]
  recipes = [settings[0], settings[1]]
  for i, s in enumerate(settings):
    for j in range(4):
      drink = drinks[(i + j) % len(drinks)]
      where = ("right-behind", 0.21) if (i + j) % 3 else ("behind", None)
      recipes.append(_join(s, drink, where[0], 0, where[1]))
  recipes += [
      _join(_row(["glass", "glass", "glass"]), _group("pitcher"), "behind", 1),
      _join(_group("teapot", yaw=90.0), _row(["cup", "cup"]), "right", 0),
      _group("teapot", ("cup", "left", 0), ("cup", "right", 0), ("fruit", "front", 0),
             yaw=90.0),
      _group("bowl", ("spoon", "right", 0, CLOSE), ("bowl", "left", 0),
             ("spoon", "right", 2, CLOSE)),
      _group("plate", ("plate", "on", 0), ("fork", "left", 0, 0.17),
             ("knife", "right", 0, 0.2)),
      _group("plate", ("fruit", "on", 0), ("plate", "right", 0), ("fruit", "on", 2)),
      _group("teapot", ("plate", "right", 0, CLOSE), ("cup", "on", 1),
             ("plate", "left", 0, CLOSE), ("cup", "on", 3)),
      _group("bowl", ("bowl", "right", 0), ("spoon", "front", 0, CLOSE, 90.0),
             ("spoon", "front", 1, CLOSE, 90.0)),
      _join(settings[2], _centred_row(["fruit", "glass", "cup"]), "behind", 0),
      _join(settings[4], _centred_row(["pitcher", "glass", "glass"]), "behind", 0),
      _join(settings[5], _centred_row(["bowl", "glass", "cup"]), "behind", 0),
      _join(settings[4] + [_e("bowl", "on", 0)],
            _centred_row(["fruit", "glass", "cup", "pitcher"]), "behind", 0),
      _join(settings[0], _centred_row(["pitcher", "glass", "glass"]), "behind", 0),
      _join(settings[3], _centred_row(["glass", "can_drink"]), "behind", 0),
  ]
  return recipes + [_mirror(recipes[i]) for i in (2, 3, 11, 14, 21, 30)]


def _coffee() -> list[list[Entry]]:
  """Cups and mugs on coasters, a remote beside a book or magazine, teapot with cups."""
  cup_coaster = _group("coaster", ("cup", "on", 0))
  mug_coaster = _group("coaster", ("mug", "on", 0))
  glass_coaster = _group("coaster", ("glass", "on", 0))
  reading = [
      _group("book", ("remote", "right", 0, CLOSE)),
      _group("magazine", ("remote", "right", 0, CLOSE)),
      _group("book", ("book", "on", 0), ("remote", "right", 0, CLOSE)),
      _group("magazine", ("book", "right", 0, CLOSE), ("remote", "front", 0, CLOSE, 90.0)),
      _group("book", ("magazine", "on", 0), ("remote", "right", 0, CLOSE)),
      _group("book", ("book", "right", 0, CLOSE), ("remote", "front", 0, CLOSE, 90.0)),
  ]
  drinks = [cup_coaster, _group("bowl"), mug_coaster, _group("glass"),
            _row(["glass", "can_drink"]),
            _group("can_drink"), _group("mug")]
  tea = [_group("teapot", ("cup", "right", 0), ("cup", "right", 1), yaw=90.0),
         _group("teapot", ("mug", "right", 0), yaw=90.0),
         _join(_group("teapot", yaw=90.0), cup_coaster, "right", 0)]
  flat = {"book", "magazine", "remote"}
  recipes = [cup_coaster, reading[0], _row(["cup", "cup", "cup"]), _row(["mug", "mug"])]
  for i, r in enumerate(reading):
    for j in range(3):
      d = drinks[(2 * i + j) % len(drinks)]
      recipes.append(_join(r, d, "right" if j != 1 else "right-behind", 0))
  for i, t in enumerate(tea):
    for j in range(2):
      r = reading[(i + 2 * j) % len(reading)]
      recipes.append(_join(t, _turn(r, flat), "front", 0))
  recipes += [
      _join(cup_coaster, cup_coaster, "right", 0),
      _row(["can_drink", "can_drink", "can_drink"]),
      _row(["glass", "glass", "glass"]),
      _group("bowl", ("glass", "right", 0), ("glass", "left", 0)),
      _join(reading[0], _row(["glass", "glass"]), "behind", 0),
      _join(_join(reading[2], mug_coaster, "right", 0), _group("can_drink"), "left-behind", 0),
      _join(_join(tea[1], _turn(reading[3], flat), "front", 0), _group("bowl"), "right", 0),
      _join(_join(tea[2], _turn(reading[0], flat), "front", 0), _row(["glass", "bowl"]),
            "behind", 0),
      _join(_join(reading[0], _join(cup_coaster, cup_coaster, "right", 0), "right", 0),
            _group("bowl"), "behind", 0),
      _join(_join(tea[0], _turn(reading[2], flat), "front", 0), mug_coaster, "right", 2),
      _join(_join(_join(tea[1], _turn(reading[0], flat), "front", 0), glass_coaster,
                  "left", 0), _group("can_drink"), "left", 3),
      _join(_join(reading[4], drinks[3], "right", 0), _group("bowl"), "behind", 0),
  ]
  turned = [_turn(recipes[i], flat) for i in (6, 9, 12)]
  return recipes + turned + [_mirror(recipes[i]) for i in (5, 9, 15, 23)]


def _office() -> list[list[Entry]]:
  """Laptop or keyboard in the centre with the mouse right, pens and markers beside a book,
  stapler, scissors and glue in a row, a drink right-behind."""
  desks = [_group("laptop", ("mouse", "right", 0, CLOSE), yaw=90.0),
           _group("keyboard", ("mouse", "right", 0, CLOSE), yaw=90.0)]
  writing = [
      _group("book", ("pen", "right", 0, CLOSE)),
      _group("book", ("marker", "right", 0, CLOSE), ("marker", "right", 1, CLOSE)),
      _group("book", ("book", "on", 0), ("pen", "right", 0, CLOSE)),
      _group("book", ("pen", "right", 0, CLOSE), ("marker", "right", 1, CLOSE)),
      _group("book", ("marker", "left", 0, CLOSE)),
      _group("book", ("pen", "left", 0, CLOSE), ("marker", "left", 1, CLOSE)),
  ]
  drinks = [_group("mug"), _group("cup"), _group("can_drink")]
  tools = [_row(["stapler", "scissors", "glue"]),
           _row(["scissors", "glue"]),
           _row(["marker", "marker", "marker"], dist=0.06),
           _row(["stapler", "glue"])]
  recipes = [desks[0], writing[1], tools[0], tools[1]]
  for i, d in enumerate(desks):
    for j, w in enumerate(writing):
      r = _join(d, _mirror(w), "left", 0) if i == 0 else _join(d, w, "behind", 0)
      if (i + j) % 3 != 2:
        r = _join(r, drinks[(i + j) % 3], "right-behind", 0)
      recipes.append(r)
  for i, d in enumerate(desks):
    for j, t in enumerate(tools):
      recipes.append(_join(d, _turn(t, {"stapler", "scissors", "glue", "marker"}), "behind", 0))
  for j, w in enumerate(writing):
    t = tools[j % len(tools)]
    ref = len(w) - 1 if w[-1][1] == "right" else 0
    wide = j % 2 and len(w) == 2
    recipes.append(_join(w, t, "right", ref) if wide else _join(w, t, "behind", 0))
  recipes += [
      _join(_group("book", ("book", "on", 0)), drinks[0], "right", 0),
      _row(["book", "book", "book"], dist=CLOSE),
      _group("book", ("book", "on", 0), ("book", "on", 1), ("mug", "right", 0, CLOSE)),
      _row(["glue", "glue", "marker", "marker"]),
      _join(_join(_join(desks[0], _mirror(writing[2]), "left", 0), drinks[0], "right-behind",
                  0), _turn(tools[3], {"stapler", "glue"}), "left-behind", 0),
      _join(_join(_join(desks[1], writing[0], "behind", 0), drinks[1], "right-behind", 0),
            _turn(tools[3], {"stapler", "glue"}), "left-behind", 0),
      _join(_join(_join(desks[0], _mirror(writing[0]), "left", 0), drinks[0], "right-behind",
                  0), _group("glue", yaw=90.0), "behind", 0),
      _join(_join(_join(desks[1], writing[2], "behind", 0), drinks[0], "right-behind", 0),
            tools[3], "left", 2),
  ]
  turned = [_turn(recipes[i], {"pen", "marker", "stapler", "scissors", "glue"})
            for i in (2, 3, 24, 27)]
  return recipes + turned + [_mirror(recipes[i]) for i in (5, 8, 12)]


def _bathroom() -> list[list[Entry]]:
  """Soap on the soap dish, toothbrush and toothpaste paired, lotion, shampoo and
  cleanser in a row."""
  soap = _group("soap_dish", ("soap", "on", 0))
  teeth = [_group("toothbrush", ("toothpaste", "right", 0, CLOSE)),
           _row(["toothbrush", "toothbrush", "toothpaste"], dist=CLOSE),
           _group("soap_dish", ("toothbrush", "right", 0, CLOSE),
                  ("toothpaste", "right", 1, CLOSE))]
  bottles = [_row(["lotion", "shampoo", "cleanser"]),
             _row(["lotion", "lotion", "shampoo"]),
             _row(["shampoo", "shampoo", "cleanser", "cleanser"]),
             _row(["cleanser", "lotion", "shampoo"])]
  recipes = [soap, bottles[0], bottles[2]]
  for i, t in enumerate(teeth):
    recipes.append(_join(soap, t, "right", 0))
  for i, b in enumerate(bottles):
    side = (soap, _group("towel", yaw=90.0), soap, _group("towel", ("toothpaste", "right", 0)))[i]
    recipes.append(_join(side, b, "right" if i % 2 else "behind", 0))
    recipes.append(_join(teeth[i % 3], b, "behind", 0))
  recipes += [
      _join(soap, soap, "right", 0),
      _group("towel", ("soap_dish", "right", 0, CLOSE), ("soap", "on", 1), yaw=90.0),
      _group("towel", ("toothbrush", "on", 0), ("toothpaste", "right", 0, CLOSE), yaw=90.0),
      _join(_join(soap, teeth[0], "right", 0), bottles[0], "behind", 0),
      _join(_join(soap, teeth[2], "right", 0), bottles[1], "behind", 0),
      _join(_group("towel", yaw=90.0), bottles[0], "behind", 0),
      _join(_group("toothpaste", ("toothbrush", "right", 0, CLOSE)), soap, "right", 1),
      _join(_join(_join(soap, teeth[0], "right", 0), bottles[1], "behind", 0),
            _group("towel", yaw=90.0), "left", 0),
      _join(_join(soap, teeth[1], "right", 0), bottles[2], "behind", 0),
  ]
  turned = [_turn(recipes[i], {"toothbrush", "toothpaste"}) for i in (3, 7, 13)]
  return recipes + turned


RULES: dict[str, Callable[[], list[list[Entry]]]] = {
    "coffee": _coffee, "dining": _dining, "office": _office, "bathroom": _bathroom}


# ---------------------------------------------------------------------------------------
# Realising a recipe.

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
