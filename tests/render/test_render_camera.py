"""Rendering through any pinhole camera (a camera JSON): both backends, one projection."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from tsjax import camera, render  # noqa: E402
from tsjax.ellipse import mask_center  # noqa: E402
from tsjax.world import objects  # noqa: E402
from tsjax.world.scene import PlacedObject, Scene  # noqa: E402

SIZE = (48, 64)


def _scene():
  coaster = objects.get_instance("coaster", 0)  # flat: its centroid is its centre's pixel
  book = objects.get_instance("book", 0)
  return Scene("coffee", (PlacedObject(coaster, 0.15, -0.2, 0.0),
                          PlacedObject(book, -0.1, 0.15, 30.0)))


def _odd_camera():
  """Moved, turned, twice the pixels, unequal focal lengths and an off-centre principal
  point: every intrinsic and extrinsic field away from the training camera's."""
  cam = camera.moved(camera.training_camera(SIZE), (0.02, -0.01, 0.03), 3.0, 2.0)
  return cam._replace(fx=cam.fx * 1.05, cx=cam.cx + 5.0, cy=cam.cy - 3.0)


@pytest.mark.parametrize("backend", render.BACKENDS)
def test_the_training_camera_renders_as_the_fixed_camera(backend):
  a = render.render(_scene(), SIZE, backend)
  b = render.render_camera(_scene(), camera.training_camera(SIZE), backend)
  np.testing.assert_array_equal(a.rgb, b.rgb)
  np.testing.assert_array_equal(a.seg, b.seg)
  np.testing.assert_allclose(a.depth, b.depth, atol=1e-5)


@pytest.mark.parametrize("backend", render.BACKENDS)
def test_a_flat_object_appears_where_the_camera_projects_it(backend):
  cam = _odd_camera()
  obs = render.render_camera(_scene(), cam, backend)
  assert obs.rgb.shape == (96, 128, 3) and obs.depth.shape == (96, 128)
  u, v, d = camera.project_points(cam, np.array([0.15, -0.2, 0.0]))
  r, c = mask_center(obs.seg == 1)
  assert (c - 0.5, r - 0.5) == pytest.approx((u, v), abs=0.5)
  heights = camera.backproject_heights(cam, obs.depth)  # the table top is at height 0
  np.testing.assert_allclose(heights[obs.seg == 0], 0.0, atol=2e-3)


def test_backends_agree_through_an_odd_camera():
  cam = _odd_camera()
  a = render.render_camera(_scene(), cam, "pybullet")
  b = render.render_camera(_scene(), cam, "mujoco")
  for k in (1, 2):
    ma, mb = a.seg == k, b.seg == k
    assert (ma & mb).sum() / (ma | mb).sum() > 0.9
    assert mask_center(ma) == pytest.approx(mask_center(mb), abs=0.5)
  both = (a.seg == 2) & (b.seg == 2)
  np.testing.assert_allclose(a.depth[both], b.depth[both], atol=3e-3)


@pytest.mark.parametrize("backend", render.BACKENDS)
def test_a_camera_that_sees_past_the_table_is_refused(backend):
  far = camera.moved(camera.training_camera(SIZE), (0.3, 0.0, 0.0))
  with pytest.raises(render.RenderError, match="sees past the table"):
    render.render_camera(_scene(), far, backend)
