import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from tsjax import render  # noqa: E402
from tsjax import camera  # noqa: E402
from tsjax.render import mujoco as rmj  # noqa: E402
from tsjax.world import bounds, objects  # noqa: E402
from tsjax.world.scene import Instance, Part, PlacedObject, Scene  # noqa: E402

BACKENDS = ("pybullet", "mujoco")


def _tile(color=(0.9, 0.1, 0.1), half=(0.05, 0.03), height=0.002) -> Instance:
  part = Part("box", (half[0], half[1], height / 2), (0.0, 0.0, height / 2),
              rgba=tuple(color) + (1.0,))
  return Instance("coaster", 0, (part,), 0.05, (2 * half[0], 2 * half[1]), height)


def _scene(layout, env="mixed") -> Scene:
  return Scene(env, tuple(PlacedObject(objects.get_instance(c, i), x, y, yaw)
                          for c, i, x, y, yaw in layout))


SCENES = [
    _scene([("plate", 0, 0.0, 0.0, 0.0), ("fork", 1, 0.0, 0.17, 0.0),
            ("knife", 2, 0.0, -0.17, 0.0), ("glass", 0, 0.2, -0.2, 0.0),
            ("mug", 3, 0.2, 0.22, 30.0), ("fruit", 2, -0.2, 0.15, 45.0),
            ("teapot", 1, -0.18, -0.25, 180.0), ("spoon", 0, 0.2, 0.0, 90.0)], "dining"),
    _scene([("laptop", 1, 0.1, -0.2, 0.0), ("mouse", 0, -0.2, 0.2, 0.0),
            ("book", 2, 0.17, 0.22, 90.0), ("stapler", 0, -0.22, -0.05, 0.0),
            ("scissors", 3, -0.18, -0.28, 135.0), ("marker", 1, -0.05, 0.3, 60.0),
            ("can_drink", 0, -0.05, 0.05, 0.0)], "office"),
    _scene([("soap_dish", 0, 0.0, 0.0, 0.0), ("shampoo", 2, 0.2, 0.2, 10.0),
            ("toothpaste", 0, -0.2, -0.2, -30.0), ("towel", 1, -0.15, 0.2, 90.0),
            ("lotion", 4, 0.2, -0.1, 0.0), ("toothbrush", 2, 0.0, -0.27, 0.0),
            ("cleanser", 3, 0.07, 0.3, 45.0)], "bathroom"),
]


def test_scenes_are_valid():
  from tsjax.world import physics
  for scene in SCENES:
    assert physics.footprint_overlaps(scene) == [] and bounds.off_workspace(scene) == []


@pytest.fixture(scope="module")
def observations():
  return {b: [render.render(s, backend=b) for s in SCENES] for b in BACKENDS}


@pytest.mark.parametrize("backend", BACKENDS)
def test_observation_types_and_ids(observations, backend):
  for scene, obs in zip(SCENES, observations[backend]):
    assert obs.rgb.shape == (96, 128, 3) and obs.rgb.dtype == np.uint8
    assert obs.depth.shape == (96, 128) and obs.depth.dtype == np.float32
    assert obs.seg.shape == (96, 128) and obs.seg.dtype == np.int16
    ids = set(np.unique(obs.seg).tolist())
    # The table covers the view; every object is visible.
    assert ids == {0} | {i + 1 for i in range(len(scene.objects))}
    table = obs.seg == 0
    np.testing.assert_allclose(obs.depth[table], camera.HEIGHT, atol=2e-3)
    for i in range(len(scene.objects)):  # objects stand on the table, above it
      d = obs.depth[obs.seg == i + 1]
      assert d.max() <= camera.HEIGHT + 1e-4 and np.median(d) < camera.HEIGHT - 1e-3


def test_backends_agree_on_masks_and_depth(observations):
  ious = []
  for scene, a, b in zip(SCENES, observations["pybullet"], observations["mujoco"]):
    for i in range(len(scene.objects)):
      ma, mb = a.seg == i + 1, b.seg == i + 1
      ious.append((ma & mb).sum() / (ma | mb).sum())
    both = (a.seg > 0) & (b.seg > 0)
    assert np.median(np.abs(a.depth[both] - b.depth[both])) < 2e-3
  assert min(ious) >= 0.8, ious


@pytest.mark.parametrize("backend", BACKENDS)
def test_flat_object_appears_at_table_to_pixel(backend):
  for x, y in [(0.0, 0.0), (0.21, -0.3), (-0.17, 0.26), (0.013, 0.037)]:
    obs = render.render(Scene("mixed", (PlacedObject(_tile(), x, y, 0.0),)), backend=backend)
    rows, cols = np.nonzero(obs.seg == 1)
    r0, c0 = camera.table_to_pixel(x, y)
    assert abs(rows.mean() + 0.5 - r0) < 1.5 and abs(cols.mean() + 0.5 - c0) < 1.5
    # 0.10 x 0.06 m at 96/0.7 rows/m and 128/0.933 cols/m
    assert 13 - 2 <= np.ptp(rows) + 1 <= 14 + 1 and 8 - 1 <= np.ptp(cols) + 1 <= 9 + 1


@pytest.mark.parametrize("backend", BACKENDS)
def test_orientation_conventions(backend):
  far_left = PlacedObject(_tile((0.1, 0.1, 0.9)), 0.25, 0.35, 0.0)  # +x, +y
  along_y = PlacedObject(_tile((0.1, 0.8, 0.1)), -0.15, -0.2, 90.0)  # long side along y
  obs = render.render(Scene("mixed", (far_left, along_y)), backend=backend)
  rows, cols = np.nonzero(obs.seg == 1)
  assert rows.max() < 24 and cols.max() < 24  # top-left corner of the image
  rows, cols = np.nonzero(obs.seg == 2)
  assert rows.min() > 48 and cols.min() > 64  # bottom-right quadrant
  assert np.ptp(cols) > 1.3 * np.ptp(rows)  # yaw 90 turns body x onto table y
  # Colours are recognisable: blue tile blue, green tile green.
  blue = obs.rgb[obs.seg == 1].mean(0)
  green = obs.rgb[obs.seg == 2].mean(0)
  assert blue[2] > blue[0] + 80 and blue[2] > blue[1] + 80
  assert green[1] > green[0] + 80 and green[1] > green[2] + 80


@pytest.mark.parametrize("backend", BACKENDS)
def test_depth_of_a_box_top(backend):
  tall = PlacedObject(_tile(half=(0.04, 0.04), height=0.1), 0.0, 0.0, 0.0)
  obs = render.render(Scene("mixed", (tall,)), backend=backend)
  r0, c0 = (int(v) for v in camera.table_to_pixel(0.0, 0.0))
  assert obs.depth[r0, c0] == pytest.approx(camera.HEIGHT - 0.1, abs=2e-3)
  assert obs.depth[2, 2] == pytest.approx(camera.HEIGHT, abs=2e-3)


def test_renderer_reuse_is_stateless():
  r = render.get_renderer("pybullet")
  first = r.render(SCENES[0])
  r.render(SCENES[1])
  again = r.render(SCENES[0])
  np.testing.assert_array_equal(first.seg, again.seg)
  np.testing.assert_array_equal(first.rgb, again.rgb)
  # The same instance twice in one scene gets two bodies.
  mug = objects.get_instance("mug", 0)
  two = r.render(Scene("coffee", (PlacedObject(mug, 0.1, 0.1, 0.0),
                                  PlacedObject(mug, -0.1, -0.1, 0.0))))
  assert {1, 2} <= set(np.unique(two.seg).tolist())


def test_paper_size_and_bad_sizes():
  obs = render.render(SCENES[0], size=(360, 480), backend="pybullet")
  assert obs.rgb.shape == (360, 480, 3)
  with pytest.raises(render.RenderError, match="3:4"):
    render.render(SCENES[0], size=(100, 100))
  with pytest.raises(render.RenderError, match="backend"):
    render.render(SCENES[0], backend="blender")


def test_scene_xml_names_bodies_joints_and_camera():
  xml = rmj.scene_xml(SCENES[1])
  model = mujoco.MjModel.from_xml_string(xml)
  n = len(SCENES[1].objects)
  assert model.njnt == n and model.nbody == n + 1
  for i in range(n):
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"obj{i}") >= 0
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"obj{i}_joint") >= 0
  cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "top")
  assert model.cam_fovy[cam] == pytest.approx(camera.intrinsics().fovy_deg)
  # Geom masses add up to each instance's mass.
  for i, obj in enumerate(SCENES[1].objects):
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"obj{i}")
    assert model.body_mass[body] == pytest.approx(obj.instance.mass, rel=1e-3)
