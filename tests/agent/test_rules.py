"""The failure rules of §VI-B on hand-made scenes whose answers are worked out by hand."""

from agent_toys import two_object_scene
from tsjax.agent import rules
from tsjax.world.scene import PlacedObject, Scene


def test_failure_rules_flag_off_table_and_overlap():
  scene = two_object_scene()
  mug, book = scene.objects
  off = Scene("coffee", (PlacedObject(mug.instance, 0.29, -0.2, 0.0), book))
  assert rules.failures(off).off == [0]
  assert rules.failures(off, off_tolerance=0.05).off == []
  inside = Scene("coffee", (PlacedObject(mug.instance, book.x, book.y, 0.0), book))
  assert rules.failures(inside).overlapping == [(0, 1)] and rules.failures(inside).overlap
  on_top = Scene("coffee", (PlacedObject(mug.instance, book.x, book.y, 0.0,
                                         z=book.instance.height), book))
  assert rules.failures(on_top).stacked == [0] and rules.failures(on_top).overlap
