"""The kit of builders: every category's instances unchanged."""

import dataclasses
import hashlib

from tsjax.world import objects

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
