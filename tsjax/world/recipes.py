"""The rules of the tidy templates, per environment, written as short recipes
(``tsjax.world.templates`` realises them into layouts).

An entry is (category, relation, reference entry, distance, yaw): the object goes
``relation`` of the earlier entry ``ref`` (or on it), its centre ``distance`` away; the
first entry of a recipe sits at the origin. A distance of None or 0 means
``templates.DEFAULT_DISTANCE``; any distance is raised until the footprints keep
``templates.GAP`` apart, so ``CLOSE`` means "right beside it". Relations are the names of
``templates.RELATIONS``; "left" is +y and "front" is -x of the table frame. ``RULES`` gives
each base environment its recipe list: recipe k becomes template ``{env}_{k:03d}``.
"""

from __future__ import annotations

from typing import Callable, Iterable

_MIRROR = {"left": "right", "right": "left", "left-front": "right-front",
           "right-front": "left-front", "left-behind": "right-behind",
           "right-behind": "left-behind"}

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
