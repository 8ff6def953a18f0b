"""The registry of the object kit: every category's instances, the seen and unseen splits,
sampling, the environments' categories, the catalog, and recolouring and scaling.

``instances(category)`` builds a fixed, deterministic list of instances with the
category's builder (``tsjax.world.kit``; seeded by a CRC32 of the category name, so every
process sees the same kit), recentred on their footprint in the body frame of
``tsjax.world.scene`` (origin at the centre of the footprint on the table, z up, long
footprint axis along +x), and marks the held-out ones ``unseen`` (the validation split and
the paper's Mixed evaluation, §VI-A): about 20 % of each category's instances, and every
instance of ``UNSEEN_CATEGORIES``.

Conventions that other modules rely on:
  * ``parts[0]`` is the body's main part; ``recolor`` repaints every part sharing its colour.
  * Sizes are realistic metres; every footprint is at most ``MAX_FOOTPRINT`` long, and the
    footprint's long side is along body x.
  * ``mesh`` parts hold only the points of a convex hull; ``hull_faces``
    (``tsjax.world.shapes``) triangulates them for renderers that need faces.

``part_points``, ``part_volume`` and ``hull_faces`` are re-exported from
``tsjax.world.shapes`` for modules not yet moved.
"""

from __future__ import annotations

import dataclasses
import functools
import zlib

import numpy as np

from tsjax import names
from tsjax.world.kit import CATEGORY_LIST
from tsjax.world.kit.category import Category
from tsjax.world.scene import Instance, Part
from tsjax.world.shapes import (COLORS, ObjectKitError, hull_faces, part_points, part_volume,
                                rgba, translate)

__all__ = [
    "CATEGORIES", "CATEGORY_NAMES", "COLORS", "Category", "ENVIRONMENTS",
    "INSTANCES_PER_CATEGORY", "MAX_FOOTPRINT", "MAX_PARTS", "ObjectKitError",
    "UNSEEN_CATEGORIES", "UNSEEN_FRACTION", "catalog", "categories_for", "get_instance",
    "hull_faces", "instances", "part_points", "part_volume", "recolor", "sample_instance",
    "scale_instance", "split_instances",
]

MAX_FOOTPRINT = 0.36  # metres, longest allowed footprint side
MAX_PARTS = 16  # parts per body (PyBullet's limit for one compound shape)
INSTANCES_PER_CATEGORY = 6
UNSEEN_FRACTION = 0.2  # share of each category's instances held out
UNSEEN_CATEGORIES = ("razor", "comb", "candle")  # whole categories held out


def _finish(category: str, instance_id: int, parts: list[Part], mass: float,
            unseen: bool) -> Instance:
  """Recentre the parts on their footprint (z = 0 at the bottom) and fill in the sizes."""
  if len(parts) > MAX_PARTS:
    raise ObjectKitError(f"{category} #{instance_id} has {len(parts)} parts (max {MAX_PARTS})")
  pts = np.concatenate([part_points(p) for p in parts])
  lo, hi = pts.min(0), pts.max(0)
  shift = (-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2])
  parts = tuple(translate(p, shift) for p in parts)
  ext = hi - lo
  return Instance(category=category, instance_id=instance_id, parts=parts,
                  mass=round(float(mass), 4),
                  footprint=(round(float(ext[0]), 5), round(float(ext[1]), 5)),
                  height=round(float(ext[2]), 5), unseen=unseen)


CATEGORIES: dict[str, Category] = {c.name: c for c in CATEGORY_LIST}
CATEGORY_NAMES: tuple[str, ...] = tuple(CATEGORIES)  # fixed order: the catalog's index
ENVIRONMENTS: dict[str, tuple[str, ...]] = {
    env: tuple(c.name for c in CATEGORY_LIST if env in c.environments)
    for env in names.BASE_ENVIRONMENTS
}
ENVIRONMENTS["mixed"] = CATEGORY_NAMES


def _seed(category: str) -> int:
  return zlib.crc32(category.encode("utf-8"))


def _unseen_ids(category: Category, n: int) -> frozenset[int]:
  if category.unseen:
    return frozenset(range(n))
  k = max(1, round(UNSEEN_FRACTION * n))
  order = np.random.default_rng(_seed(category.name) + 1).permutation(n)
  return frozenset(int(i) for i in order[:k])


def _category(name: str) -> Category:
  try:
    return CATEGORIES[name]
  except (KeyError, TypeError):
    raise ObjectKitError(f"unknown category {name!r}") from None


@functools.lru_cache(maxsize=None)
def instances(category: str) -> tuple[Instance, ...]:
  """The fixed, deterministic list of instances of a category."""
  cat = _category(category)
  rng = np.random.default_rng(_seed(category))
  unseen = _unseen_ids(cat, INSTANCES_PER_CATEGORY)
  out = []
  for i in range(INSTANCES_PER_CATEGORY):
    main = cat.palette[i % len(cat.palette)]
    accent = cat.accents[i % len(cat.accents)]
    parts = cat.generator(rng, main, accent, i)
    mass = float(rng.uniform(*cat.mass))
    out.append(_finish(category, i, parts, mass, i in unseen))
  return tuple(out)


def get_instance(category: str, instance_id: int) -> Instance:
  """Instance ``instance_id`` of a category; raises ObjectKitError if there is none."""
  insts = instances(category)
  if not isinstance(instance_id, (int, np.integer)) or not 0 <= instance_id < len(insts):
    raise ObjectKitError(f"category {category!r} has no instance {instance_id!r} "
                         f"(ids 0..{len(insts) - 1})")
  return insts[int(instance_id)]


def split_instances(category: str, split: str = "train") -> tuple[Instance, ...]:
  """The instances of one split: "train" (seen), "unseen" (held out) or "any"."""
  insts = instances(category)
  if split == "any":
    return insts
  if split == "train":
    return tuple(i for i in insts if not i.unseen)
  if split == "unseen":
    return tuple(i for i in insts if i.unseen)
  raise ObjectKitError(f"unknown split {split!r} (train, unseen or any)")


def sample_instance(rng: np.random.Generator, category: str, split: str = "train") -> Instance:
  """A uniformly drawn instance of a category from one split (consumes one draw of rng)."""
  pool = split_instances(category, split)
  if not pool:
    raise ObjectKitError(f"category {category!r} has no {split!r} instances")
  return pool[int(rng.integers(len(pool)))]


def categories_for(environment: str, split: str = "train") -> tuple[str, ...]:
  """Categories of an environment that have instances in ``split``."""
  if environment not in ENVIRONMENTS:
    raise ObjectKitError(f"unknown environment {environment!r} "
                         f"(one of {', '.join(ENVIRONMENTS)})")
  return tuple(c for c in ENVIRONMENTS[environment] if split_instances(c, split))


def recolor(instance: Instance, color: str | tuple[float, float, float]) -> Instance:
  """The instance with its main colour (that of ``parts[0]``) replaced by ``color``
  (a name of ``COLORS`` or an (r, g, b) triple in [0, 1])."""
  if isinstance(color, str):
    if color not in COLORS:
      raise ObjectKitError(f"unknown colour {color!r}")
    paint = rgba(color)
  else:
    rgb = tuple(float(c) for c in color)
    if len(rgb) != 3 or not all(0.0 <= c <= 1.0 for c in rgb):
      raise ObjectKitError(f"a colour must be a name or [r, g, b] in [0, 1], got {color!r}")
    paint = rgb + (1.0,)
  main = instance.parts[0].rgba
  parts = tuple(dataclasses.replace(p, rgba=paint) if p.rgba == main else p
                for p in instance.parts)
  return dataclasses.replace(instance, parts=parts)


def scale_instance(instance: Instance, s: float) -> Instance:
  """The instance scaled uniformly by ``s`` about its origin (mass by s³)."""
  s = float(s)
  if not s > 0.0:
    raise ObjectKitError(f"scale must be positive, got {s}")

  def scale(p: Part) -> Part:
    pos = tuple(c * s for c in p.pos)
    size = tuple(c * s for c in p.size)
    verts = tuple(tuple(c * s for c in v) for v in p.vertices)
    return dataclasses.replace(p, pos=pos, size=size, vertices=verts)

  return dataclasses.replace(
      instance, parts=tuple(scale(p) for p in instance.parts),
      mass=instance.mass * s ** 3,
      footprint=(instance.footprint[0] * s, instance.footprint[1] * s),
      height=instance.height * s)


def catalog() -> list[dict]:
  """JSON-able description of the kit, one entry per category in ``CATEGORY_NAMES`` order
  (the dataset stores categories as indices into this list)."""
  out = []
  for name in CATEGORY_NAMES:
    cat = CATEGORIES[name]
    out.append({
        "name": name,
        "environments": list(cat.environments),
        "unseen": cat.unseen,
        "instances": [{
            "instance_id": inst.instance_id,
            "unseen": inst.unseen,
            "footprint": [inst.footprint[0], inst.footprint[1]],
            "height": inst.height,
            "mass": inst.mass,
            "num_parts": len(inst.parts),
        } for inst in instances(name)],
    })
  return out
