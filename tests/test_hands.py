"""Hand footprints: where a grasp's fingers lie in each bin's patch, how they turn with the
patch, the hand check of validity (fingers that do not fit, no feasible grasp), and the
hands kept through compact, stack and a grown patch side."""

import dataclasses

import numpy as np
import pytest

from tests.robot.robot_scenes import synthetic
from tsjax import camera, dynamics, hands, perception, planning_state, validity
from tsjax.ellipse import fit_ellipse
from tsjax.robot.config import PlannerConfig
from tsjax.robot.depth import backproject
from tsjax.robot.grasps import plan_grasp_on
from tsjax.robot.hand import FINGER_HALF_WIDTH, FINGER_THICKNESS

SIZE = camera.DEFAULT_SIZE  # 7.3 mm pixels
PIXEL = float(np.mean(camera.metres_per_pixel(SIZE)))


def perceive(boxes, n=None, patch=None, config=PlannerConfig(), size=SIZE):
  """(PatchScene with hands, seg, depth, PatchScene) of synthetic boxes (x, y, yaw, L, W,
  h) at image ``size``, the rotation axes from depth."""
  seg, depth = synthetic(boxes, size)
  rgb = np.zeros(size + (3,), np.uint8)
  rgb[seg > 0] = 200
  ps = perception.observe(rgb, seg, n or len(boxes), 2, patch, depth=depth)
  return hands.with_hands(ps, seg, depth, config, depth_axis=True), seg, depth, ps


def test_hand_lies_where_the_grasp_is():
  """A 12 x 4 cm box along x: the centroid grasp closes along y; bin 0 needs (almost) no
  turn, so the hand of bin 0 is the fingers' region as the camera sees it at the grasp's
  height, cut at the patch's crop: the pixels under both fingers' centres, no pixel
  outside the fingers' sweep, none on the object itself."""
  scene, seg, depth, _ = perceive([(0.05, -0.1, 0.0, 0.12, 0.04, 0.03)])
  g = plan_grasp_on(*backproject(depth), seg == 1, PlannerConfig())[0]
  assert g.strategy == "centroid" and abs(g.yaw_deg - 90.0) < 2.0
  p = scene.patches.shape[2]
  top, left = perception.crop_origin(fit_ellipse(seg == 1, depth).center, p)
  hand = np.asarray(scene.hands[0, 0])
  centres, _ = hands.hand_points(g)
  for x, y in centres:  # one per finger
    row, col = camera.project(x, y, g.z, SIZE)
    assert hand[int(row) - top, int(col) - left]
  rows, cols = np.nonzero(hand)
  x, y = camera.pixel_to_table_at_height(rows + top + 0.5, cols + left + 0.5, g.z, SIZE)
  along, across = np.abs(y - g.y), np.abs(x - g.x)  # closing along y
  outer = g.width / 2 + 0.012 + FINGER_THICKNESS  # the opening's margin, then the finger
  assert np.all((along >= g.width / 2 - PIXEL) & (along <= outer + PIXEL))
  assert np.all(across <= FINGER_HALF_WIDTH + PIXEL)
  assert (cols < p // 2).any() and (cols >= p // 2).any()  # both fingers
  assert not (hand & np.asarray(dynamics.covers(scene.patches[0, 0]))).any()


@pytest.mark.parametrize("yaw", [30.0, 100.0, 155.0])
def test_hand_turns_with_the_patch(yaw):
  """The hand of bin r of a box turned ``yaw`` is the hand the same box shows when it
  stands at bin r's angle (rasterised without any turn), as its patch's footprint is: the
  same centre, the same sense of rotation (the wrong sense would leave the fingers 2·|yaw -
  angle| = 20-80 degrees off). At 2.6 mm pixels; the two boxes' masks, and so their
  grasps' widths and centres, differ by their pixels' sampling (up to a pixel)."""
  size = (192, 256)
  box = (0.05, -0.1, yaw, 0.12, 0.04, 0.03)
  turned = perceive([box], size=size)[0]
  for r, angle in enumerate((0.0, 90.0)):
    upright = perceive([box[:2] + (angle,) + box[3:]], size=size)[0]
    assert upright.patches.shape == turned.patches.shape
    for field in (lambda s: s.hands[0, r], lambda s: dynamics.covers(s.patches[0, r])):
      a, b = np.asarray(field(turned)), np.asarray(field(upright))
      assert (a ^ b).sum() <= 0.35 * b.sum(), (r, (a ^ b).sum(), b.sum())
      centroid = lambda m: np.argwhere(m).mean(0)
      assert np.hypot(*(centroid(a) - centroid(b))) < 1.25


def _beside(gap: float, height: float = 0.02):
  """Box 0 (10 x 4 cm, far away) moved by the action to cell (6, 8) at bin 0, its major
  axis along x (the fingers close along y), and box 1 beside that place along y with
  ``gap`` metres between the two tops as the camera sees them."""
  i, j = 6, 8
  cx, cy = camera.cell_to_table(i, j, SIZE)
  s = camera.HEIGHT / (camera.HEIGHT - height)  # a top at that height is seen s times out
  y1 = (cy + 0.02 * s + gap) / s + 0.02
  boxes = [(-0.18, -0.28, 0.0, 0.10, 0.04, height), (cx / s, y1, 0.0, 0.10, 0.04, height)]
  return boxes, (0, i, j, 0)


@pytest.mark.parametrize("gap,fits", [(1.0 * FINGER_THICKNESS, False),
                                      (1.5 * FINGER_THICKNESS, False),
                                      (3.5 * FINGER_THICKNESS, True)])
def test_a_place_the_object_fits_but_its_fingers_do_not_is_invalid(gap, fits):
  boxes, action = _beside(gap)
  scene, _, _, _ = perceive(boxes)
  o, i, j, r = action
  plain = validity.valid_actions(scene, scene.poses)
  checked = validity.valid_actions(scene, scene.poses, hands=True)
  assert bool(plain[o, i, j, r])  # the object's own footprint fits
  assert bool(checked[o, i, j, r]) == fits
  assert not (np.asarray(checked) & ~np.asarray(plain)).any()  # the check only removes
  if fits:  # with a free pixel around the object as well
    assert bool(validity.valid_actions(scene, scene.poses, clearance=1, hands=True)[o, i, j, r])


def test_an_object_with_no_feasible_grasp_has_no_valid_move():
  """A 14 x 12 cm block is wider than the gripper opens; without suction it has no grasp."""
  config = PlannerConfig(suction=False)
  scene, seg, depth, _ = perceive([(0.1, -0.2, 0.0, 0.14, 0.12, 0.04),
                                (-0.1, 0.2, 0.0, 0.10, 0.04, 0.03)], config=config)
  assert plan_grasp_on(*backproject(depth), seg == 1, config)[0].strategy == "none"
  assert not np.asarray(scene.hands[0]).any() and np.asarray(scene.hands[1]).any()
  plain = np.asarray(validity.valid_actions(scene, scene.poses))
  checked = np.asarray(validity.valid_actions(scene, scene.poses, hands=True))
  assert plain[0].any() and not checked[0].any()
  assert checked[1].any()


def test_objects_left_without_a_hand_have_no_valid_move():
  """``hands.without``: the objects the closed loop could not start a move of lose every
  move under the check; the others keep theirs; an empty set leaves the scene as it is."""
  scene, _, _, _ = perceive([(0.1, -0.2, 0.0, 0.10, 0.04, 0.03),
                             (-0.1, 0.2, 0.0, 0.10, 0.04, 0.03)])
  before = np.asarray(validity.valid_actions(scene, scene.poses, hands=True))
  assert before[0].any() and before[1].any()
  stuck = hands.without(scene, {0})
  after = np.asarray(validity.valid_actions(stuck, stuck.poses, hands=True))
  assert not after[0].any()
  np.testing.assert_array_equal(after[1], before[1])
  assert hands.without(scene, set()) is scene


def test_the_hand_check_off_is_the_plain_rule():
  scene, _, _, _ = perceive([(0.1, -0.2, 20.0, 0.12, 0.04, 0.03),
                             (-0.05, 0.1, 70.0, 0.1, 0.05, 0.05)])
  without = scene._replace(hands=None)
  a, b = validity.footprints(scene), validity.footprints(without)
  for x, y in zip(a, b):
    np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
  with pytest.raises(ValueError, match="needs a scene with hands"):
    validity.footprints(without, hands=True)


def test_a_hand_past_the_patch_grows_the_patch_side():
  """Patches of 16 px (12 cm) cannot hold a 12 cm box's fingers in every turn: the scene's
  patch side grows until they fit, and nothing else about the scene changes."""
  boxes = [(0.05, -0.1, 40.0, 0.12, 0.04, 0.03), (-0.1, 0.15, 0.0, 0.06, 0.03, 0.02)]
  scene, seg, depth, small = perceive(boxes, patch=16)
  p = scene.patches.shape[2]
  assert p > 16 and (p - 16) % 2 == 0 and scene.hands.shape == (2, 2, p, p)
  grown = planning_state.resize_patches(small, p)
  for x, y in zip(grown, scene._replace(hands=None)):
    if x is not None:
      np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
  g = plan_grasp_on(*backproject(depth), seg == 1, PlannerConfig())[0]
  e = fit_ellipse(seg == 1, depth)
  full = hands.bin_hands(g, e, 2, p + 20, SIZE)  # room to spare: nothing cut
  np.testing.assert_array_equal(full[:, 10:-10, 10:-10], np.asarray(scene.hands[0]))
  assert not full[:, :10].any() and not full[:, -10:].any()


def test_compact_and_stack_keep_the_hands():
  boxes, _ = _beside(1.5 * FINGER_THICKNESS)
  scene, _, _, _ = perceive(boxes, n=3)
  small = planning_state.compact(scene)
  assert small.patches.shape[2] < scene.patches.shape[2]
  valid = lambda s: np.asarray(validity.valid_actions(s, s.poses, hands=True))
  np.testing.assert_array_equal(valid(small), valid(scene))
  other, _, _, _ = perceive([(0.0, 0.0, 10.0, 0.2, 0.03, 0.02)], n=3)
  both = planning_state.stack([small, planning_state.compact(other)])
  assert both.hands.shape == both.patches.shape[:-1] and both.hands.shape[:2] == (2, 3)
  one = lambda b: type(small)(*(None if x is None else x[b] for x in both))
  np.testing.assert_array_equal(valid(one(0)), valid(small))


def test_the_search_config_switch_is_off_by_default():
  from tsjax.config import SearchConfig
  assert SearchConfig().hand_check is False
  assert dataclasses.replace(SearchConfig(), hand_check=True).hand_check
