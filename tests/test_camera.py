import json
import re

import numpy as np
import pytest

from tsjax import camera


def test_table_pixel_round_trip():
  rng = np.random.default_rng(0)
  x = rng.uniform(-0.3, 0.3, 50)
  y = rng.uniform(-0.4, 0.4, 50)
  for size in [(96, 128), (360, 480)]:
    r, c = camera.table_to_pixel(x, y, size)
    x2, y2 = camera.pixel_to_table(r, c, size)
    np.testing.assert_allclose(x2, x, atol=1e-12)
    np.testing.assert_allclose(y2, y, atol=1e-12)


def test_orientation_far_edge_on_top_left_is_plus_y():
  r_far, _ = camera.table_to_pixel(0.3, 0.0)
  r_near, _ = camera.table_to_pixel(-0.3, 0.0)
  _, c_left = camera.table_to_pixel(0.0, 0.4)
  _, c_right = camera.table_to_pixel(0.0, -0.4)
  assert r_far < r_near and c_left < c_right
  # The table centre is the image centre.
  np.testing.assert_allclose(camera.table_to_pixel(0.0, 0.0), (48.0, 64.0))


def test_cells_cover_the_image_and_round_trip():
  hg, wg = camera.DEFAULT_GRID
  rows, cols = np.meshgrid(np.arange(hg), np.arange(wg), indexing="ij")
  x, y = camera.cell_to_table(rows, cols)
  r2, c2 = camera.table_to_cell(x, y)
  np.testing.assert_array_equal(r2, rows)
  np.testing.assert_array_equal(c2, cols)


def test_projection_of_raised_points_moves_outwards():
  r0, c0 = camera.project(0.2, 0.2, 0.0)
  r1, c1 = camera.project(0.2, 0.2, 0.1)
  assert r1 < r0 and c1 < c0  # further from the centre (48, 64), towards the top-left


def test_image_angle_to_yaw():
  # Image +col is table -y (yaw -90); image +row is table -x (yaw 180 == -180).
  np.testing.assert_allclose(camera.image_angle_to_yaw(0.0), -90.0)
  assert abs(abs(camera.image_angle_to_yaw(90.0)) - 180.0) < 1e-9


# --- any pinhole camera: the camera JSON --------------------------------------------------


def test_training_camera_projects_as_the_fixed_camera():
  rng = np.random.default_rng(1)
  pts = np.stack([rng.uniform(-0.3, 0.3, 20), rng.uniform(-0.4, 0.4, 20),
                  rng.uniform(0.0, 0.2, 20)], axis=1)
  for size in [(96, 128), (360, 480)]:
    u, v, d = camera.project_points(camera.training_camera(size), pts)
    r, c = camera.project(pts[:, 0], pts[:, 1], pts[:, 2], size)
    np.testing.assert_allclose(v + 0.5, r, atol=1e-9)  # OpenCV centres at integers
    np.testing.assert_allclose(u + 0.5, c, atol=1e-9)
    np.testing.assert_allclose(d, camera.HEIGHT - pts[:, 2], atol=1e-12)


def test_plane_homography_of_twice_the_pixels_and_of_a_turned_camera():
  base = camera.training_camera()
  # Twice the pixels: u' + 0.5 = 2 (u + 0.5), so u' = 2u + 0.5.
  np.testing.assert_allclose(camera.plane_homography(base, camera.moved(base, scale=2.0)),
                             [[2, 0, 0.5], [0, 2, 0.5], [0, 0, 1]], atol=1e-12)
  # Turned by 90° about its axis (square pixels): its x axis becomes its old y (table -x),
  # its y its old -x (table +y), so the table centre stays at the principal point and the
  # table's +y, left in the training image, points down the image (+v).
  sq = base._replace(fy=base.fx)
  turned = camera.moved(sq, roll_deg=90.0)
  u0, v0, _ = camera.project_points(turned, np.zeros(3))
  u1, v1, _ = camera.project_points(turned, np.array([0.0, 0.1, 0.0]))
  assert (u0, v0) == pytest.approx((sq.cx, sq.cy))
  assert u1 == pytest.approx(u0, abs=1e-9) and v1 == pytest.approx(v0 + 0.1 * sq.fx / 1.2)
  # Moved 2 cm along +x (towards the far edge, image up): the table shifts down in the image.
  shifted = camera.moved(base, (0.02, 0.0, 0.0))
  h = camera.plane_homography(base, shifted)
  np.testing.assert_allclose(h, [[1, 0, 0], [0, 1, 0.02 * base.fy / camera.HEIGHT], [0, 0, 1]],
                             atol=1e-12)


def test_backprojected_heights_of_the_training_camera():
  cam = camera.training_camera((6, 8))
  depth = np.full((6, 8), camera.HEIGHT, np.float32)
  depth[2, 3] = camera.HEIGHT - 0.1
  h = camera.backproject_heights(cam, depth)
  np.testing.assert_allclose(h[2, 3], 0.1, atol=1e-6)
  np.testing.assert_allclose(np.delete(h.ravel(), 2 * 8 + 3), 0.0, atol=1e-6)


def test_camera_json_round_trip(tmp_path):
  cam = camera.moved(camera.training_camera(), (0.02, -0.01, 0.05), 3.0, 2.0)
  path = tmp_path / "cam.json"
  camera.save_camera(cam, path)
  back = camera.load_camera(path)
  assert back[:6] == cam[:6]
  np.testing.assert_array_equal(back.world_from_camera, cam.world_from_camera)
  assert sorted(json.loads(path.read_text())) == sorted(camera.CAMERA_KEYS)


@pytest.mark.parametrize("change, message", [
    (lambda d: d.pop("cy"), "missing key 'cy'"),
    (lambda d: d.update(k1=0.1), "unknown key 'k1'"),
    (lambda d: d.update(width=0), "'width' must be a positive integer"),
    (lambda d: d.update(fx="big"), "'fx' must be a finite number"),
    (lambda d: d.update(fy=0), "focal lengths must be positive"),
    (lambda d: d.update(world_from_camera=[[1, 0, 0], [0, 1, 0], [0, 0, 1]]), "4×4"),
    (lambda d: d["world_from_camera"][1].__setitem__(0, 0.0), "singular"),
    (lambda d: d["world_from_camera"][0].__setitem__(1, -2.0), "not a rigid motion"),
    (lambda d: d.update(world_from_camera=[[-1, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, 1.2],
                                           [0, 0, 0, 1]]), "not a rigid motion"),  # mirror
    (lambda d: d.update(world_from_camera=[[0, -1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 1.2],
                                           [0, 0, 0, 1]]), "looking down"),
])
def test_bad_camera_json_names_the_file_and_the_field(tmp_path, change, message):
  d = camera.camera_to_dict(camera.training_camera())
  change(d)
  path = tmp_path / "cam.json"
  path.write_text(json.dumps(d))
  with pytest.raises(camera.CameraError, match=re.escape(f"{path}: ") + ".*" +
                     re.escape(message)):
    camera.load_camera(path)


def test_camera_file_errors(tmp_path):
  with pytest.raises(camera.CameraError, match="cannot read the camera"):
    camera.load_camera(tmp_path / "missing.json")
  (tmp_path / "bin.json").write_bytes(b"\xff\xfe\x00")
  with pytest.raises(camera.CameraError, match="not a text file"):
    camera.load_camera(tmp_path / "bin.json")
  (tmp_path / "bad.json").write_text("{")
  with pytest.raises(camera.CameraError, match="not valid JSON"):
    camera.load_camera(tmp_path / "bad.json")
