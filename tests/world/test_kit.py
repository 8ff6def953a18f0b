"""The kit of builders: every category's instances unchanged, their characteristic parts,
and palettes that keep categories apart."""

import dataclasses
import hashlib

import numpy as np
import pytest

from tsjax.world import objects, shapes

# sha256 of every category's instances (CATEGORY_NAMES order, every float to 1e-9): any
# change to a builder, the part helpers, the seeding or the recentring changes it.
INSTANCES_SHA256 = "a0823b9998e69eaf1a190744db21619dd7eee6ff5047a5c5445114e07d7ef8e5"


def _text(v) -> str:
  """A dataclass, tuple or scalar as text, floats to 1e-9 (nanometres, micrograms)."""
  if dataclasses.is_dataclass(v):
    return "(" + ",".join(f"{f.name}={_text(getattr(v, f.name))}"
                          for f in dataclasses.fields(v)) + ")"
  if isinstance(v, (tuple, list)):
    return "[" + ",".join(_text(x) for x in v) + "]"
  if isinstance(v, float):
    return f"{round(v, 9) + 0.0:.9f}"
  return repr(v)


def test_every_category_builds_the_recorded_instances():
  digest = hashlib.sha256()
  for name in objects.CATEGORY_NAMES:
    for inst in objects.instances(name):
      digest.update(_text(inst).encode())
  assert digest.hexdigest() == INSTANCES_SHA256


def _parts_near_x(inst, x_lo, x_hi):
  out = []
  for p in inst.parts:
    pts = shapes.part_points(p)
    if pts[:, 0].min() >= x_lo and pts[:, 0].max() <= x_hi:
      out.append(pts)
  return out


def test_shapes_have_their_characteristic_parts():
  for inst in objects.instances("fork"):
    half = inst.footprint[0] / 2
    handle = shapes.part_points(inst.parts[0])  # parts[0] is the handle
    assert handle[:, 0].min() == pytest.approx(-half, abs=2e-5)
    assert inst.footprint[1] > 1.5 * np.ptp(handle[:, 1])  # a head wider than the handle
    tines = _parts_near_x(inst, 0.3 * half, half + 2e-5)
    assert len(tines) >= 4
  for inst in objects.instances("spoon"):
    handle = shapes.part_points(inst.parts[0])
    assert inst.footprint[1] > 2.0 * np.ptp(handle[:, 1])  # the bowl
  for inst in objects.instances("mug"):
    body = inst.parts[0]
    assert body.kind == "cylinder"
    # The handle sticks out along +x beyond the body.
    assert inst.footprint[0] > inst.footprint[1] + 0.015
  for inst in objects.instances("plate"):
    assert inst.height < 0.1 * inst.footprint[0]
    assert abs(inst.footprint[0] - inst.footprint[1]) < 1e-3
  for inst in objects.instances("laptop"):
    assert inst.height > 0.15  # open screen
    assert any(p.quat[0] != 0.0 for p in inst.parts)  # the tilted screen
  for inst in objects.instances("scissors"):
    kinds = [p.kind for p in inst.parts]
    assert kinds.count("mesh") == 2 and kinds.count("box") >= 12  # two blades, two rings
  for inst in objects.instances("knife"):
    assert inst.height < 0.02 and inst.footprint[0] > 8 * inst.footprint[1]


def test_palettes_differ_between_categories():
  palettes = [objects.CATEGORIES[c].palette for c in objects.CATEGORY_NAMES]
  assert len(set(palettes)) == len(palettes)
  plate = np.array(objects.get_instance("plate", 0).parts[0].rgba[:3])
  fork = np.array(objects.get_instance("fork", 1).parts[0].rgba[:3])
  assert np.abs(plate - fork).max() > 0.3
