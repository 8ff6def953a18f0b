"""Evaluation scenarios: messy starting scenes per environment (paper §VI-B).

"As the initial states, random objects are spawned on the table in random positions and
orientations." A scenario of environment ``env`` is:

* a combination of categories — the categories of one of the environment's held-out
  ("val") templates (``tsjax.world.templates``), cut to ``max_objects``; for ``mixed``
  categories of two different environments plus a held-out category
  (``Category.unseen``), filled up from the whole kit,
* one instance per object — any instance for the four environments, an unseen instance
  (``Instance.unseen``) for ``mixed`` where the category has one,
* random collision-free poses: x ∈ U(−0.3, 0.3), y ∈ U(−0.4, 0.4) kept ``margin`` inside
  the table edge for the object's footprint, yaw ∈ U(−180°, 180°), footprints at least
  ``gap`` apart,
* settled with physics (``tsjax.world.physics.settle``) and checked: no object off the
  table, no overlapping pair; a draw that fails is redrawn.

Everything is a pure function of (seed, env, index): ``scenario(seed, env, i)`` is the
same scene in every process, whatever else was sampled before.
"""

from __future__ import annotations

import dataclasses
import zlib
from typing import NamedTuple

import numpy as np

from tsjax import names
from tsjax.world import bounds, objects, physics, templates
from tsjax.world.scene import PlacedObject, Scene

BASE_ENVIRONMENTS = ("coffee", "dining", "office", "bathroom")


class ScenarioError(ValueError):
  """A scenario that cannot be drawn (unknown environment, no room on the table, ...)."""


@dataclasses.dataclass(frozen=True)
class ScenarioConfig:
  """How evaluation scenes are drawn.

  ``min_objects``/``max_objects`` bound the number of objects (templates with more are
  cut, per-environment draws pick uniformly in the range).
  """

  min_objects: int = 3
  max_objects: int = 5
  table_x: tuple[float, float] = (-0.3, 0.3)
  table_y: tuple[float, float] = (-0.4, 0.4)
  margin: float = 0.02  # footprint box kept this far inside the table edge, metres
  gap: float = 0.02  # smallest gap between two footprints at spawn, metres
  attempts: int = 200  # pose draws per object before the whole layout is redrawn
  layouts: int = 20  # whole layouts (poses + settling) in the drawn order, then as many
  # largest first, before giving up
  settle: bool = True  # drop and settle with PyBullet (off in fast unit tests)

  def __post_init__(self):
    if not 1 <= self.min_objects <= self.max_objects:
      raise ScenarioError(f"need 1 <= min_objects <= max_objects, got "
                          f"{self.min_objects}, {self.max_objects}")


class Scenario(NamedTuple):
  name: str  # "<env>-<seed>-<index>", the "scene" field of an episode record
  env: str
  index: int
  scene: Scene


def rng_for(seed: int, env: str, index: int) -> np.random.Generator:
  """The generator of scenario (seed, env, index); independent of any other draw."""
  env_key = zlib.crc32(env.encode())
  return np.random.default_rng([int(seed), env_key, int(index)])


# ------------------------------------------------------------------------- categories


def draw_categories(rng: np.random.Generator, env: str,
                    config: ScenarioConfig = ScenarioConfig()) -> tuple[str, ...]:
  """The categories of one scenario (see the module docstring)."""
  if env not in names.ENVIRONMENTS:
    raise ScenarioError(f"unknown environment {env!r} (known: {', '.join(names.ENVIRONMENTS)})")
  if env == "mixed":
    return _mixed_categories(rng, config)
  held_out = tuple(tpl for tpl in templates.templates_for(env, "val")
                   if tpl.num_objects >= config.min_objects)
  if held_out:
    cats = list(held_out[int(rng.integers(len(held_out)))].categories)
    if len(cats) > config.max_objects:
      keep = np.sort(rng.choice(len(cats), config.max_objects, replace=False))
      cats = [cats[k] for k in keep]
    return tuple(cats)
  vocab = [c for c in objects.ENVIRONMENTS[env] if not objects.CATEGORIES[c].unseen]
  n = int(rng.integers(config.min_objects, config.max_objects + 1))
  return tuple(vocab[k] for k in rng.choice(len(vocab), n, replace=len(vocab) < n))


def _mixed_categories(rng: np.random.Generator, config: ScenarioConfig) -> tuple[str, ...]:
  """Seen categories of two different environments, plus one held-out category
  (``Category.unseen``) when there is room, filled up from the whole kit."""
  n = int(rng.integers(max(config.min_objects, 2), max(config.max_objects, 2) + 1))
  seen = lambda cats: [c for c in cats if not objects.CATEGORIES[c].unseen]
  pick = rng.choice(len(BASE_ENVIRONMENTS), 2, replace=False)
  chosen = [_choice(rng, seen(objects.ENVIRONMENTS[BASE_ENVIRONMENTS[k]])) for k in pick]
  unseen = [c for c in objects.CATEGORY_NAMES if objects.CATEGORIES[c].unseen]
  if unseen and len(chosen) < n:
    chosen.append(_choice(rng, unseen))
  while len(chosen) < n:
    chosen.append(_choice(rng, objects.CATEGORY_NAMES))
  return tuple(chosen[k] for k in rng.permutation(len(chosen)))


def _choice(rng: np.random.Generator, items):
  items = tuple(items)
  return items[int(rng.integers(len(items)))]


def draw_instances(rng: np.random.Generator, env: str, categories):
  """One instance per category: unseen ones for ``mixed`` where the category has any."""
  out = []
  for c in categories:
    if env == "mixed" and any(i.unseen for i in objects.instances(c)):
      out.append(objects.sample_instance(rng, c, split="unseen"))
    else:
      out.append(objects.sample_instance(rng, c, split="any"))
  return tuple(out)


# ------------------------------------------------------------------------------ poses


def draw_poses(rng: np.random.Generator, instances, config: ScenarioConfig = ScenarioConfig(),
               largest_first: bool = False) -> list[PlacedObject] | None:
  """Random placements, footprints ``margin`` inside the table and ``gap`` apart
  (``physics.footprint_polygon``), drawn object by object in the given order, or from the
  largest footprint down (``largest_first``; returned in the given order all the same);
  None when some object found no room in ``config.attempts`` draws."""
  (x0, x1), (y0, y1) = config.table_x, config.table_y
  order = list(range(len(instances)))
  if largest_first:
    order.sort(key=lambda k: -float(np.prod(instances[k].footprint)))
  polys: list[np.ndarray] = []
  placed = {}
  for k in order:
    inst = instances[k]
    for _ in range(config.attempts):
      obj = PlacedObject(inst, float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)),
                         float(rng.uniform(-180.0, 180.0)))
      poly = physics.footprint_polygon(obj, config.gap / 2)
      lo, hi = poly.min(0), poly.max(0)
      if (lo[0] < x0 + config.margin or hi[0] > x1 - config.margin
          or lo[1] < y0 + config.margin or hi[1] > y1 - config.margin):
        continue
      if any(physics.polygons_intersect(poly, other) for other in polys):
        continue
      polys.append(poly)
      placed[k] = obj
      break
    else:
      return None
  return [placed[k] for k in range(len(instances))]


def is_valid(scene: Scene) -> bool:
  """No object off the table (``tsjax.world.bounds.off_workspace``, tolerance 0) and no
  overlapping pair (``tsjax.world.physics.overlapping_pairs``)."""
  return not bounds.off_workspace(scene) and not physics.overlapping_pairs(scene)


def scenario(seed: int, env: str, index: int,
             config: ScenarioConfig = ScenarioConfig()) -> Scenario:
  """Scenario ``index`` of environment ``env`` under ``seed`` (deterministic).

  Raises:
    ScenarioError: unknown environment, or no valid layout in ``2 * config.layouts``
      draws (half of them largest first).
  """
  rng = rng_for(seed, env, index)
  cats = draw_categories(rng, env, config)
  insts = draw_instances(rng, env, cats)
  # Objects in the drawn order first; if that never finds room (a laptop drawn after
  # small objects scattered over the table), largest first.
  for attempt in range(2 * config.layouts):
    placed = draw_poses(rng, insts, config, largest_first=attempt >= config.layouts)
    if placed is None:
      continue
    scene = Scene(environment=env, objects=tuple(placed), table_x=config.table_x,
                  table_y=config.table_y)
    if config.settle:
      scene = physics.settle(scene)
      if not is_valid(scene):
        continue
    return Scenario(f"{env}-{seed}-{index:04d}", env, int(index), scene)
  raise ScenarioError(f"scenario {env}-{seed}-{index}: no valid layout of {list(cats)} "
                      f"in {2 * config.layouts} draws")


def scenarios(seed: int, env: str, count: int, config: ScenarioConfig = ScenarioConfig(),
              start: int = 0) -> list[Scenario]:
  """Scenarios ``start .. start + count - 1`` of one environment."""
  return [scenario(seed, env, i, config) for i in range(start, start + count)]
