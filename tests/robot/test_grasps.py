"""Grasp planning from masks and depth: the centroid grasp, the jaw and suction samplers,
and which grasps are the same."""

import dataclasses
import math

import numpy as np
import pytest

from tsjax import camera, geometry
from tsjax.robot import grasps, hand, suction, types
from tsjax.robot.config import PlannerConfig
from tsjax.robot.depth import backproject

from robot_scenes import SIZE, add_disc, synthetic


@pytest.mark.parametrize("yaw", [0.0, 30.0, 100.0])
def test_grasp_on_synthetic_box(yaw):
  x0, y0, length, width, h = 0.12, -0.2, 0.12, 0.05, 0.06
  seg, depth = synthetic([(x0, y0, yaw, length, width, h)])
  g, major = grasps.plan_grasp(seg, depth, 0)
  mpp = camera.metres_per_pixel(SIZE)[0]
  assert (g.x, g.y) == pytest.approx((x0, y0), abs=mpp)  # the centroid
  assert geometry.wrap_deg(major - yaw, 180.0) == pytest.approx(0.0, abs=2.0)
  # The fingers close across the minor axis; the width is the box's width.
  assert geometry.wrap_deg(g.yaw_deg - (yaw + 90.0), 180.0) == pytest.approx(0.0, abs=2.0)
  assert g.width == pytest.approx(width, abs=2 * mpp)
  assert g.top_z == pytest.approx(h, abs=1e-4)
  # A flat-topped box alone: grasp_depth below the top, but the palm (0.039 above the
  # grasp point) keeps palm_clearance (0.01) over the lid: 0.06 - min(0.035, 0.029).
  assert g.z == pytest.approx(h - 0.029, abs=1e-4)


def test_grasp_height_clamped_above_the_table_and_raised_for_the_palm():
  cfg = PlannerConfig()
  seg, depth = synthetic([(0.0, 0.0, 0.0, 0.15, 0.02, 0.004)])  # a fork-like flat thing
  g, _ = grasps.plan_grasp(seg, depth, 0)
  assert g.z == pytest.approx(cfg.min_grasp_height)
  # A tall box 6 cm away along the closing direction (+y here) is under the palm.
  seg, depth = synthetic([(0.0, 0.0, 0.0, 0.15, 0.02, 0.004),
                          (0.0, 0.06, 0.0, 0.03, 0.03, 0.15)])
  g, _ = grasps.plan_grasp(seg, depth, 0, PlannerConfig(grasp_mode="centroid"))
  assert g.z == pytest.approx(0.15 - hand.PALM_ABOVE_GRASP + cfg.palm_clearance,
                              abs=1e-4)
  # Raised 11 cm above a 4 mm object its fingers would close on air: the sampler takes
  # it 3-4 cm along, the fingertips as low as they go, the hand clear of the box.
  assert not grasps.reaches(g, cfg)
  xy, h = backproject(depth)
  sampled = grasps.plan_grasp(seg, depth, 0, cfg)[0]
  assert sampled.strategy == "part" and sampled.z == pytest.approx(cfg.min_grasp_height)
  assert 0.02 < abs(sampled.x) < cfg.max_lever and abs(sampled.y) < 0.01
  assert not hand.under_hand(xy[seg == 2] - (sampled.x, sampled.y), sampled.yaw_deg).any()


def test_a_short_object_beside_a_tall_one_is_not_grasped_above_its_top():
  """The centroid grasp's hand (21 cm along the closing direction, +y here) would come
  down on a 20 cm bottle 8 cm beside a 3 cm high tube: the palm rule raises that grasp
  14 cm above the tube. The samplers find a grasp whose fingertips reach the tube and
  whose hand clears the bottle (suction first for so low an object, else the jaws)."""
  seg, depth = synthetic([(0.0, 0.0, 0.0, 0.16, 0.04, 0.03),
                          (0.0, 0.08, 0.0, 0.04, 0.04, 0.2)])
  xy, h = backproject(depth)
  cfg = PlannerConfig()
  raised = grasps.plan_grasp_on(xy, h, seg == 1, PlannerConfig(grasp_mode="centroid"))[0]
  assert raised.z - hand.FINGERTIP_BELOW_GRASP > 0.1 and not grasps.reaches(raised, cfg)
  for config, kind in ((cfg, "suction"), (PlannerConfig(suction=False), "part")):
    g = grasps.plan_grasp_on(xy, h, seg == 1, config)[0]
    assert g.strategy == kind
    assert g.z - hand.FINGERTIP_BELOW_GRASP <= 0.03 - (
        config.min_engagement if kind == "part" else 0.0) + 1e-9
    d = xy[seg == 2] - (g.x, g.y)
    assert not hand.under_hand(d, g.yaw_deg).any()  # the bottle is not under the hand


def test_jaw_grasps_stay_near_the_footprint_centroid():
  """A laptop-like object: a 30 x 20 cm base 1.8 cm high and a 1 cm thick lid standing
  20 cm high along its back edge. The lid's edge fits between the fingers, 10 cm from
  the footprint's centroid (``max_lever`` 8 cm): held there, it swings out of the pads.
  The base is sucked instead; without suction there is no grasp."""
  seg, depth = synthetic([(0.05, 0.0, 0.0, 0.30, 0.20, 0.018),
                          (0.05, -0.105, 0.0, 0.30, 0.01, 0.2)], camera.DEFAULT_SIZE)
  seg[seg == 2] = 1
  xy, h = backproject(depth)
  mask = seg == 1
  anywhere = grasps.jaw_grasps(xy, h, mask, (0.05, 0.0), PlannerConfig(max_lever=1.0))
  assert anywhere and all(abs(g.y + 0.105) < 0.015 for g in anywhere)  # on the lid
  assert grasps.jaw_grasps(xy, h, mask, (0.05, 0.0)) == []
  g = grasps.plan_grasp_on(xy, h, mask, PlannerConfig())[0]
  assert g.strategy == "suction" and g.top_z == pytest.approx(0.018, abs=1e-3)
  assert grasps.plan_grasp_on(xy, h, mask, PlannerConfig(suction=False))[0].strategy == "none"


def test_centroid_corrected_for_perspective():
  """A tall box far off the optical axis shows one side; its mask centroid moves towards
  the image centre but the top-band centroid does not."""
  from tsjax import ellipse
  seg, depth = synthetic([(0.2, 0.3, 0.0, 0.05, 0.05, 0.2)])
  # Paint the visible side as the object too, at lower heights (the inner side faces +x?
  # no: the camera is at the origin, so the sides facing the origin, -x and -y, show).
  rows, cols = np.indices(SIZE)
  for z in np.linspace(0.0, 0.2, 41):
    x, y = camera.pixel_to_table_at_height(rows + 0.5, cols + 0.5, z, SIZE)
    side = (np.abs(x - 0.2) <= 0.025) & (np.abs(y - 0.3) <= 0.025) & (seg == 0)
    seg[side] = 1
    depth[side] = camera.HEIGHT - z
  ell = ellipse.fit_ellipse(seg == 1)
  naive = camera.pixel_to_table_at_height(*ell.center, 0.2, SIZE)
  g, _ = grasps.plan_grasp(seg, depth, 0)
  mpp = camera.metres_per_pixel(SIZE)[0]
  assert math.dist(naive, (0.2, 0.3)) > 0.01  # the plain centroid is off by > 1 cm
  assert (g.x, g.y) == pytest.approx((0.2, 0.3), abs=1.5 * mpp)


def test_narrow_objects_keep_the_centroid_grasp():
  seg, depth = synthetic([(0.1, -0.05, 30.0, 0.12, 0.05, 0.06)])
  g, _ = grasps.plan_grasp(seg, depth, 0)
  assert g.strategy == "centroid"
  assert (g.x, g.y) == pytest.approx((0.1, -0.05), abs=camera.metres_per_pixel(SIZE)[0])


def test_wide_flat_box_is_sucked_at_its_centre_and_has_no_jaw_grasp():
  seg, depth = synthetic([(0.05, 0.0, 0.0, 0.14, 0.12, 0.04)],  # a 12 cm wide block
                         camera.DEFAULT_SIZE)
  g, _ = grasps.plan_grasp(seg, depth, 0)
  assert g.strategy == "suction" and g.width == 0.0
  mpp = camera.metres_per_pixel(camera.DEFAULT_SIZE)[0]
  assert (g.x, g.y) == pytest.approx((0.05, 0.0), abs=1.5 * mpp)  # its centre: no torque
  assert g.top_z == pytest.approx(0.04, abs=1e-3)
  # The closed fingertips press suction_press into the top; the grasp point is above them.
  cfg = PlannerConfig()
  assert g.z == pytest.approx(0.04 - cfg.suction_press + hand.FINGERTIP_BELOW_GRASP,
                              abs=1e-3)
  g, _ = grasps.plan_grasp(seg, depth, 0, PlannerConfig(suction=False))
  assert g.strategy == "none"
  old, _ = grasps.plan_grasp(seg, depth, 0, PlannerConfig(grasp_mode="centroid"))
  assert old.strategy == "centroid" and old.width > hand.GRIPPER_MAX_OPENING
  with pytest.raises(types.PlanError, match="grasp_mode"):
    grasps.plan_grasp(seg, depth, 0, PlannerConfig(grasp_mode="rim"))


def test_suction_seals_only_on_a_flat_part_and_the_hand_must_clear_its_neighbours():
  size = camera.DEFAULT_SIZE
  mpp = camera.metres_per_pixel(size)[0]
  # A 16 x 14 cm tray 2 cm high, with a 3 cm wide, 1 cm high ridge along its middle.
  tray = [(0.0, 0.0, 0.0, 0.16, 0.14, 0.02), (0.0, 0.0, 0.0, 0.16, 0.03, 0.03)]
  seg, depth = synthetic(tray, size)
  seg = (seg > 0).astype(np.int16)
  cfg = PlannerConfig()
  xy, heights = backproject(depth)
  g = suction.plan_suction(xy, heights, seg == 1, (0.0, 0.0), 0.0, cfg)
  assert g.strategy == "suction"
  # The ridge's top is 3 cm wide, more than the 2.4 cm cup: the cup sits on it, at the
  # centre (the cheapest), with the ridge's height.
  assert g.top_z == pytest.approx(0.03, abs=1e-3) and abs(g.y) <= 1.5 * mpp
  # A ridge 1.5 cm wide is too narrow to seal on and makes the tray's top uneven near it:
  # the cup goes on the tray's flat floor, a cup radius plus a pixel beside the ridge.
  seg, depth = synthetic([tray[0], (0.0, 0.0, 0.0, 0.16, 0.015, 0.03)], size)
  seg = (seg > 0).astype(np.int16)
  xy, heights = backproject(depth)
  g = suction.plan_suction(xy, heights, seg == 1, (0.0, 0.0), 0.0, cfg)
  assert g.top_z == pytest.approx(0.02, abs=1e-3)
  assert abs(g.y) >= 0.0075 + cfg.suction_radius - mpp
  # A 20 cm tower beside a small tray: the hand cannot come down on the tray there.
  seg, depth = synthetic([(0.0, 0.0, 0.0, 0.09, 0.09, 0.02),
                          (0.0, 0.075, 0.0, 0.04, 0.04, 0.20)], size)
  xy, heights = backproject(depth)
  along_y = suction.plan_suction(xy, heights, seg == 1, (0.0, 0.0), 90.0, cfg)
  along_x = suction.plan_suction(xy, heights, seg == 1, (0.0, 0.0), 0.0, cfg)
  assert along_y is None  # the hand, 21 cm along its closing direction, meets the tower
  assert along_x is not None and along_x.strategy == "suction"
  # No flat disc at all (a 1.2 cm wide bar): no suction grasp.
  seg, depth = synthetic([(0.0, 0.0, 0.0, 0.16, 0.012, 0.01)], size)
  xy, heights = backproject(depth)
  assert suction.plan_suction(xy, heights, seg == 1, (0.0, 0.0), 0.0, cfg) is None


def _open_box(x0, y0, side, wall, h):
  """Four walls of a square open box (no floor seen: the table shows inside)."""
  c = side / 2 - wall / 2
  return [(x0 + c, y0, 0.0, wall, side, h), (x0 - c, y0, 0.0, wall, side, h),
          (x0, y0 + c, 0.0, side, wall, h), (x0, y0 - c, 0.0, side, wall, h)]


def test_rim_grasp_straddles_the_wall_of_a_wide_container():
  x0, y0, side, wall, h = 0.05, 0.05, 0.14, 0.008, 0.05
  size = camera.DEFAULT_SIZE  # 7.3 mm pixels: the wall is about one pixel wide
  seg, depth = synthetic(_open_box(x0, y0, side, wall, h), size)
  seg = (seg > 0).astype(np.int16)  # one object
  g, _ = grasps.plan_grasp(seg, depth, 0)
  assert g.strategy == "rim"
  # On a wall's centre line, closing across it (along x for the x walls, y for the y ones).
  c = side / 2 - wall / 2
  mpp = camera.metres_per_pixel(size)[0]
  on_x_wall = abs(abs(g.x - x0) - c) <= 1.5 * mpp and abs(g.yaw_deg % 180.0) < 1.0
  on_y_wall = abs(abs(g.y - y0) - c) <= 1.5 * mpp and abs(g.yaw_deg - 90.0) < 1.0
  assert on_x_wall or on_y_wall, g
  assert g.width == pytest.approx(wall, abs=2 * mpp)
  # The inner finger goes down inside: the fingertips below the rim, above the table.
  assert 0.0 < g.z - hand.FINGERTIP_BELOW_GRASP < h - 0.02
  # The nearest wall to the robot (base at x = -0.46) wins: the -x wall.
  assert on_x_wall and g.x < x0


def test_jaw_and_suction_grasps_agree_with_the_single_grasp_samplers():
  """jaw_grasps: one grasp per closing direction, cheapest first, the first being
  sample_grasps'; suction_grasps over several yaws: plan_suction's grasp at each."""
  seg, depth = synthetic([(0.05, -0.1, 20.0, 0.05, 0.05, 0.06)])
  xy, heights = backproject(depth)
  mask = seg == 1
  jaws = grasps.jaw_grasps(xy, heights, mask, (0.05, -0.1))
  assert len(jaws) >= 2 and jaws[0] == grasps.sample_grasps(xy, heights, mask, (0.05, -0.1))
  assert len({g.yaw_deg for g in jaws}) == len(jaws)
  cost = [math.hypot(g.x - 0.05, g.y + 0.1) + 0.3 * math.hypot(g.x + 0.46, g.y)
          - min(g.top_z - (g.z - hand.FINGERTIP_BELOW_GRASP), 0.03) for g in jaws]
  assert cost == sorted(cost)
  yaws = (0.0, 45.0, 100.0)
  sucked = suction.suction_grasps(xy, heights, mask, (0.05, -0.1), yaws)
  assert [g.yaw_deg for g in sucked] == list(yaws)
  for g, y in zip(sucked, yaws):
    assert g == suction.plan_suction(xy, heights, mask, (0.05, -0.1), y)


def test_same_grasp_compares_kind_position_and_closing_direction():
  g = types.Grasp(0.0, 0.0, 0.03, 10.0, 0.05, 0.06, "centroid")
  assert grasps.same_grasp(g, g._replace(strategy="part", x=0.008, yaw_deg=178.0))
  assert not grasps.same_grasp(g, g._replace(x=0.02))  # 2 cm away
  assert not grasps.same_grasp(g, g._replace(yaw_deg=40.0))  # 30 degrees turned
  assert not grasps.same_grasp(g, g._replace(strategy="suction"))
  s = g._replace(strategy="suction")
  assert grasps.same_grasp(s, s._replace(yaw_deg=100.0))  # a cup is round


def test_contact_tilt_is_the_tangent_of_the_normals_angle_to_the_pad():
  """Row 0: normals 30 degrees off +u (mean of two edge points at 20 and 40 degrees is
  30): tan 30. Row 1: square faces: 0. Row 2: the normal faces away from the pad: inf.
  Row 3: no normal (flat map): 0."""
  eu, ev = np.array([1.0, 0.0]), np.array([0.0, 1.0])
  unit = lambda deg: [math.cos(math.radians(deg)), math.sin(math.radians(deg))]
  normals = np.array([[unit(20), unit(40)], [unit(0), unit(0)], [unit(180), unit(180)],
                      [[0.0, 0.0], [0.0, 0.0]]])
  edge = np.ones((4, 2), bool)
  tilt = grasps.contact_tilt(edge, normals, eu, ev, +1.0)
  assert tilt[0] == pytest.approx(math.tan(math.radians(30.0)))
  assert tilt[1] == 0.0 and tilt[2] == np.inf and tilt[3] == 0.0
  # The other pad faces -u: there the first three swap roles.
  flipped = grasps.contact_tilt(edge, -normals, eu, ev, -1.0)
  assert flipped[0] == pytest.approx(tilt[0]) and flipped[1] == 0.0
  assert grasps.contact_tilt(edge, normals, eu, ev, -1.0)[1] == np.inf


def _round(handle: bool, r=0.04, h=0.09, size=camera.DEFAULT_SIZE):
  """A round cup 8 cm across, 9 cm high (top only), with or without a handle on its +x
  side: a 1 cm wide bar from its wall out to 2.6 cm beyond it, 8 cm up."""
  seg = np.zeros(size, np.int16)
  depth = np.full(size, camera.HEIGHT, np.float32)
  x0, y0 = 0.05, 0.1
  if handle:
    bar, bar_depth = synthetic([(x0 + r + 0.012, y0, 0.0, 0.03, 0.01, 0.08)], size)
    seg[bar == 1], depth[bar == 1] = 1, bar_depth[bar == 1]
  add_disc(seg, depth, x0, y0, r, h, 1)
  xy, heights = backproject(depth)
  return xy, heights, seg == 1, (x0, y0)


def test_a_round_body_wider_than_the_opening_is_not_squeezed_across_a_chord():
  """The fingers open to 8 cm, less 4 mm a side: a chord of an 8 cm cup they fit across
  lies at least sqrt(4^2 - 3.6^2) = 1.74 cm from its centre, where the wall turns 25.8
  degrees from the pads, outside the 20-degree friction test: no jaw grasp, even with the
  antipodal test's tolerance opened (which at 7.3 mm pixels lets some chords through).
  Without the friction test (friction_angle 90) the sampler squeezes such chords."""
  xy, h, mask, centre = _round(handle=False)
  assert grasps.jaw_grasps(xy, h, mask, centre) == []
  loose = PlannerConfig(contact_tolerance=1.0)
  assert grasps.jaw_grasps(xy, h, mask, centre, loose) == []
  chords = grasps.jaw_grasps(xy, h, mask, centre,
                             dataclasses.replace(loose, friction_angle=90.0))
  assert chords and all(math.hypot(g.x - centre[0], g.y - centre[1]) > 0.015 for g in chords)
  g = grasps.plan_grasp_on(xy, h, mask, PlannerConfig())[0]
  assert g.strategy == "suction"  # its flat top instead


def test_a_cup_with_a_handle_is_held_by_the_handle():
  """The handle's 1 cm bar is squeezed across (closing along y, the bar 2.6-5.6 cm from
  the centre) and not the body's chords."""
  xy, h, mask, centre = _round(handle=True)
  found = grasps.jaw_grasps(xy, h, mask, centre)
  assert found
  for g in found:
    assert g.strategy == "part" and g.x - centre[0] > 0.04 and abs(g.y - centre[1]) < 0.01
    assert abs(float(geometry.wrap_deg(g.yaw_deg - 90.0, 180.0))) <= 30.0
    assert g.width < 0.025


def test_a_handle_gives_way_to_suction_on_a_flat_top():
  """The handle's grasp lies 5 cm from the footprint's centroid, beyond ``suction_lever``
  (2.5 cm): the cup's flat top is sucked near its centre instead. Without suction, or with
  the lever allowed, the handle is held."""
  xy, h, mask, centre = _round(handle=True)
  g = grasps.plan_grasp_on(xy, h, mask, PlannerConfig())[0]
  assert g.strategy == "suction"
  assert math.hypot(g.x - centre[0], g.y - centre[1]) < PlannerConfig().suction_lever
  for cfg in (PlannerConfig(suction=False), PlannerConfig(suction_lever=0.06)):
    g = grasps.plan_grasp_on(xy, h, mask, cfg)[0]
    assert g.strategy == "part" and g.x - centre[0] > 0.04


@pytest.mark.parametrize("gap,centroid", [(0.008, False), (0.05, True)])
def test_the_centroid_grasps_fingers_do_not_come_down_on_a_neighbour(gap, centroid):
  """A knife-like bar (20 x 2 cm, 1 cm high) and a 3 cm high box ``gap`` beside it across
  its major axis, where the closing fingers are: opened to 2 + 2 x 1.2 cm, they come down
  1.2-2.6 cm from the bar's side. At 8 mm a finger would land on the box: the centroid
  grasp is raised above the bar and given up for another grasp; at 5 cm it stays, as low
  as it goes (the palm clears the box)."""
  seg, depth = synthetic([(0.0, 0.0, 0.0, 0.20, 0.02, 0.01),
                          (0.0, 0.01 + gap + 0.03, 0.0, 0.20, 0.06, 0.03)])
  xy, h = backproject(depth)
  g = grasps.plan_grasp_on(xy, h, seg == 1, PlannerConfig())[0]
  assert (g.strategy == "centroid") == centroid
  if centroid:
    assert g.z == pytest.approx(PlannerConfig().min_grasp_height, abs=1e-6)
  landing = grasps.fingers_at(xy[seg == 2] - (g.x, g.y), g.yaw_deg, g.width, PlannerConfig())
  tip = g.z - hand.FINGERTIP_BELOW_GRASP
  assert g.strategy == "suction" or not (h[seg == 2][landing] > tip).any()


def test_a_thin_object_too_wide_for_the_centroid_grasp_is_held_across_a_thin_part():
  """Scissors-like: blades 10 x 1.4 cm, 4 mm high, joined at their pivot to finger rings
  (two 4 x 4 cm square loops of 5 mm bars, 6 mm high) 9 cm across together: too wide
  across for the centroid grasp, and far thinner than ``min_engagement``. The sampler
  squeezes the blades with the fingertips as low as they go."""
  bars = [(0.05, 0.0, 0.0, 0.10, 0.014, 0.004)]
  for cy in (-0.0225, 0.0225):  # two square loops of 5 mm bars, 6 mm high
    bars += [(-0.02, cy + dy, 0.0, 0.04, 0.005, 0.006) for dy in (-0.0175, 0.0175)]
    bars += [(-0.02 + dx, cy, 0.0, 0.005, 0.04, 0.006) for dx in (-0.0175, 0.0175)]
  seg, depth = synthetic(bars)
  mask = seg > 0
  xy, h = backproject(depth)
  found = grasps.jaw_grasps(xy, h, mask, tuple(xy[mask].mean(axis=0)))
  assert found
  g = found[0]
  cfg = PlannerConfig()
  assert g.z == pytest.approx(cfg.min_grasp_height, abs=1e-6)  # as low as it goes
  assert g.x > 0.0 and abs(g.y) < 0.01 and g.width < 0.03  # across the blades
  assert grasps.plan_grasp_on(xy, h, mask, cfg)[0].strategy == "part"


def test_a_blade_lying_flat_is_sucked_rather_than_pinched_by_its_edge():
  cfg = PlannerConfig()
  # A knife's blade: 3 mm tall, so the pads (their tips 1.5 mm above the table at the
  # lowest) would squeeze 1.5 mm of its edge, under min_pinch = 3 mm.
  seg, depth = synthetic([(0.0, 0.0, 0.0, 0.15, 0.03, 0.003)])
  g, _ = grasps.plan_grasp(seg, depth, 0, cfg)
  assert g.strategy == "suction"
  for other in (dataclasses.replace(cfg, min_pinch=0.0), PlannerConfig(suction=False)):
    pinched, _ = grasps.plan_grasp(seg, depth, 0, other)
    assert pinched.strategy == "centroid" and not grasps.pinches(pinched, cfg)
  # 6 mm tall, the pads squeeze 4.5 mm of its side: the centroid grasp stands.
  seg, depth = synthetic([(0.0, 0.0, 0.0, 0.15, 0.03, 0.006)])
  g, _ = grasps.plan_grasp(seg, depth, 0, cfg)
  assert g.strategy == "centroid" and grasps.pinches(g, cfg)


@pytest.mark.parametrize("width, tight", [(0.060, False), (0.070, True)])
def test_a_box_the_fingers_may_not_fit_around_is_sucked(width, tight):
  """A 12 cm box, 10 cm tall: 6 cm across, its centroid grasp leaves the fingers 10 mm a
  side; 7 cm across, within a pixel of the 4 mm margin, it is sucked on its flat top
  (still held by the fingers without suction)."""
  seg, depth = synthetic([(0.05, 0.1, 0.0, 0.12, width, 0.10)])
  xy, h = backproject(depth)
  g = grasps.plan_grasp_on(xy, h, seg == 1, PlannerConfig())[0]
  assert g.strategy == ("suction" if tight else "centroid")
  pixel_m = float(np.mean(camera.metres_per_pixel(seg.shape)))
  g = grasps.plan_grasp_on(xy, h, seg == 1, PlannerConfig(suction=False))[0]
  assert g.strategy == "centroid" and grasps.tight(g.width, pixel_m, PlannerConfig()) == tight
