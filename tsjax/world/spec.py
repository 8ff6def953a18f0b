"""Scene specs: the JSON a user writes to describe a table to tidy (DESIGN.md, "Scene spec").

A spec is one scene or ``{"scenes": [scene, ...]}``; a scene is::

    {"environment": "dining",                      # coffee | dining | office | bathroom | mixed
     "table": {"x": [-0.3, 0.3], "y": [-0.4, 0.4]},  # optional, metres (this is the default)
     "objects": [{"category": "fork",               # a name of tsjax.world.objects.CATEGORIES
                  "size": 2,                        # optional: int instance id, or float scale
                  "instance": 2,                    # optional instance id (with a float size)
                  "color": "red",                   # optional: a COLORS name or [r, g, b] in [0, 1]
                  "x": 0.1, "y": -0.2, "yaw": 30}]}  # metres, metres, degrees

Bad specs are refused with ``SpecError`` naming the scene and object, e.g.
``scene 0, object 3 ("frok"): unknown category 'frok' (did you mean 'fork'?)``.
"""

from __future__ import annotations

import difflib
import json
import math
import os
from typing import Any

from tsjax import camera
from tsjax.world import bounds, objects
from tsjax.world.physics import footprint_polygon, polygons_intersect
from tsjax.world.scene import Instance, PlacedObject, Scene

DEFAULT_MAX_OBJECTS = 12
SCALE_RANGE = (0.5, 2.0)
SCENE_KEYS = {"environment", "table", "objects", "name"}
OBJECT_KEYS = {"category", "size", "instance", "color", "x", "y", "yaw"}
EDGE_SLACK = 1e-9  # metres an object's body may pass the table edge by (rounding)


class SpecError(ValueError):
  """A scene spec that cannot be used; the message names the offending item."""


def _is_number(v) -> bool:
  return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _range(value, where: str, what: str) -> tuple[float, float]:
  if (not isinstance(value, (list, tuple)) or len(value) != 2
      or not all(_is_number(v) for v in value) or not value[0] < value[1]):
    raise SpecError(f"{where}: table {what} must be [min, max] with min < max, got {value!r}")
  return float(value[0]), float(value[1])


def _table(spec: dict, where: str) -> tuple[tuple[float, float], tuple[float, float]]:
  table = spec.get("table")
  if table is None:
    return camera.TABLE_X, camera.TABLE_Y
  if not isinstance(table, dict) or set(table) != {"x", "y"}:
    raise SpecError(f'{where}: "table" must be {{"x": [min, max], "y": [min, max]}}, '
                    f"got {table!r}")
  tx, ty = _range(table["x"], where, "x"), _range(table["y"], where, "y")
  for (lo, hi), half, axis in ((tx, camera.VIEW_X, "x"), (ty, camera.VIEW_Y, "y")):
    if lo < -half - 1e-9 or hi > half + 1e-9:
      raise SpecError(f"{where}: table {axis} [{lo}, {hi}] leaves the camera view "
                      f"[{-half:.3f}, {half:.3f}]")
  return tx, ty


def _instance(obj: dict, where: str) -> Instance:
  category = obj["category"]
  if category not in objects.CATEGORIES:
    near = difflib.get_close_matches(str(category), objects.CATEGORY_NAMES, n=1)
    hint = f" (did you mean {near[0]!r}?)" if near else ""
    raise SpecError(f"{where}: unknown category {category!r}{hint}")
  size, inst_id = obj.get("size"), obj.get("instance")
  n = len(objects.instances(category))
  if isinstance(size, int) and not isinstance(size, bool):
    if inst_id is not None:
      raise SpecError(f'{where}: give the instance either as an integer "size" or as '
                      f'"instance", not both')
    inst_id, size = size, None
  if inst_id is None:
    inst_id = 0
  if not isinstance(inst_id, int) or isinstance(inst_id, bool) or not 0 <= inst_id < n:
    raise SpecError(f"{where}: instance id must be an integer in 0..{n - 1}, got {inst_id!r}")
  inst = objects.get_instance(category, inst_id)
  if size is not None:
    lo, hi = SCALE_RANGE
    if not _is_number(size) or not lo <= size <= hi:
      raise SpecError(f'{where}: "size" must be an instance id or a scale in [{lo}, {hi}], '
                      f"got {size!r}")
    if size != 1.0:
      inst = objects.scale_instance(inst, float(size))
  color = obj.get("color")
  if color is not None:
    if isinstance(color, str):
      if color not in objects.COLORS:
        near = difflib.get_close_matches(color, list(objects.COLORS), n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise SpecError(f"{where}: unknown colour {color!r}{hint}")
    elif (not isinstance(color, (list, tuple)) or len(color) != 3
          or not all(_is_number(c) and 0.0 <= c <= 1.0 for c in color)):
      raise SpecError(f'{where}: "color" must be a colour name or [r, g, b] in [0, 1], '
                      f"got {color!r}")
    inst = objects.recolor(inst, color if isinstance(color, str) else tuple(color))
  return inst


def _check_keys(d: dict, allowed, required, where: str) -> None:
  """SpecError naming the first key of ``d`` not ``allowed``, or the first ``required`` one
  missing."""
  extra = set(d) - set(allowed)
  if extra:
    raise SpecError(f"{where}: unknown key {sorted(extra)[0]!r} "
                    f"(allowed: {', '.join(sorted(allowed))})")
  for key in required:
    if key not in d:
      raise SpecError(f"{where}: missing key {key!r}")


def scene_from_spec(spec: Any, max_objects: int = DEFAULT_MAX_OBJECTS,
                    index: int = 0) -> Scene:
  """Validate one scene spec (a dict) and build its ``Scene`` (objects resting, z = 0).

  An object is off the table by the one off-table rule, on its true shape
  (``tsjax.world.bounds``), not its footprint box: an object whose box corner passes the
  edge while its body stays on the table is accepted. Starts overlap when the footprint
  rectangles intersect (``physics.polygons_intersect``).

  Raises:
    SpecError: malformed spec, unknown environment/category/colour/instance, no objects
      or more than ``max_objects``, an object off the table or overlapping another one.
  """
  where = f"scene {index}"
  if not isinstance(spec, dict):
    raise SpecError(f"{where}: a scene must be a JSON object, got {type(spec).__name__}")
  _check_keys(spec, SCENE_KEYS, ("environment", "objects"), where)
  env = spec["environment"]
  if env not in objects.ENVIRONMENTS:
    raise SpecError(f"{where}: unknown environment {env!r} "
                    f"(one of {', '.join(objects.ENVIRONMENTS)})")
  table_x, table_y = _table(spec, where)
  objs = spec["objects"]
  if not isinstance(objs, list):
    raise SpecError(f'{where}: "objects" must be a list, got {type(objs).__name__}')
  if not objs:
    raise SpecError(f'{where}: no objects (a scene to tidy needs at least one)')
  placed = []
  for j, obj in enumerate(objs):
    label = obj.get("category") if isinstance(obj, dict) else None
    owhere = f"{where}, object {j}" + (f' ("{label}")' if isinstance(label, str) else "")
    if j >= max_objects:
      raise SpecError(f"{owhere}: more than the maximum of {max_objects} objects "
                      f"(the scene has {len(objs)})")
    if not isinstance(obj, dict):
      raise SpecError(f"{owhere}: an object must be a JSON object, got {type(obj).__name__}")
    _check_keys(obj, OBJECT_KEYS, ("category", "x", "y", "yaw"), owhere)
    if not isinstance(obj["category"], str):
      raise SpecError(f'{owhere}: "category" must be a string, got {obj["category"]!r}')
    for key in ("x", "y", "yaw"):
      if not _is_number(obj[key]):
        raise SpecError(f"{owhere}: {key!r} must be a finite number, got {obj[key]!r}")
    inst = _instance(obj, owhere)
    p = PlacedObject(inst, float(obj["x"]), float(obj["y"]), float(obj["yaw"]))
    body = bounds.body_points(p)
    if bounds.leaves_table(body, table_x, table_y, EDGE_SLACK):
      (x0, x1), (y0, y1) = table_x, table_y
      raise SpecError(
          f"{owhere}: off the table (body x [{body[:, 0].min():.3f}, "
          f"{body[:, 0].max():.3f}], y [{body[:, 1].min():.3f}, {body[:, 1].max():.3f}]; "
          f"table x [{x0}, {x1}], y [{y0}, {y1}])")
    poly = footprint_polygon(p)
    for k, q in enumerate(placed):
      if polygons_intersect(poly, footprint_polygon(q)):
        raise SpecError(f'{owhere}: overlaps object {k} ("{q.instance.category}") '
                        f"at the start (their footprints intersect)")
    placed.append(p)
  return Scene(environment=env, objects=tuple(placed), table_x=table_x, table_y=table_y)


def scenes_from_json(data: Any, max_objects: int = DEFAULT_MAX_OBJECTS) -> list[Scene]:
  """Scenes of a parsed spec: one scene, or ``{"scenes": [...]}``."""
  if isinstance(data, dict) and "scenes" in data:
    if set(data) != {"scenes"}:
      extra = sorted(set(data) - {"scenes"})[0]
      raise SpecError(f'unknown top-level key {extra!r} next to "scenes"')
    if not isinstance(data["scenes"], list) or not data["scenes"]:
      raise SpecError('"scenes" must be a non-empty list of scenes')
    return [scene_from_spec(s, max_objects, i) for i, s in enumerate(data["scenes"])]
  return [scene_from_spec(data, max_objects, 0)]


def load_scenes(path: str | os.PathLike, max_objects: int = DEFAULT_MAX_OBJECTS) -> list[Scene]:
  """Read and validate a scene-spec JSON file (one scene or ``{"scenes": [...]}``).

  Raises:
    SpecError: unreadable file, not UTF-8 text, invalid JSON, or an invalid scene (see
      ``scene_from_spec``); the message starts with the file name.
  """
  try:
    with open(path, encoding="utf-8") as f:
      text = f.read()
  except OSError as e:
    raise SpecError(f"{path}: cannot read the scene spec ({e.strerror})") from None
  except UnicodeDecodeError as e:
    raise SpecError(f"{path}: not UTF-8 text (byte {e.start}); a scene spec is JSON"
                    ) from None
  try:
    data = json.loads(text)
  except json.JSONDecodeError as e:
    raise SpecError(f"{path}: not valid JSON (line {e.lineno} column {e.colno}: {e.msg})"
                    ) from None
  try:
    return scenes_from_json(data, max_objects)
  except SpecError as e:
    raise SpecError(f"{path}: {e}") from None


def _color_of(inst: Instance, base: Instance):
  rgba = inst.parts[0].rgba
  if rgba == base.parts[0].rgba:
    return None
  for name, rgb in objects.COLORS.items():
    if objects.recolor(base, name).parts[0].rgba == rgba:
      return name
  return [round(c, 6) for c in rgba[:3]]


def scene_to_spec(scene: Scene) -> dict:
  """The spec of a scene (inverse of ``scene_from_spec`` for kit instances, possibly scaled
  and recoloured); poses keep x, y and yaw only."""
  objs = []
  for p in scene.objects:
    inst = p.instance
    base = objects.get_instance(inst.category, inst.instance_id)
    entry: dict = {"category": inst.category}
    scale = inst.footprint[0] / base.footprint[0] if base.footprint[0] else 1.0
    if abs(scale - 1.0) > 1e-9:
      entry["instance"] = inst.instance_id
      entry["size"] = round(scale, 9)
    else:
      entry["size"] = inst.instance_id
    unscaled = objects.scale_instance(inst, 1.0 / scale) if abs(scale - 1.0) > 1e-9 else inst
    color = _color_of(unscaled, base)
    if color is not None:
      entry["color"] = color
    entry.update(x=float(p.x), y=float(p.y), yaw=float(p.yaw))
    objs.append(entry)
  return {"environment": scene.environment,
          "table": {"x": list(scene.table_x), "y": list(scene.table_y)},
          "objects": objs}


def dump_scenes(scenes: list[Scene], path: str | os.PathLike) -> None:
  """Write scenes as ``{"scenes": [...]}`` atomically."""
  tmp = f"{path}.tmp"
  with open(tmp, "w", encoding="utf-8") as f:
    json.dump({"scenes": [scene_to_spec(s) for s in scenes]}, f, indent=1)
  os.replace(tmp, path)

