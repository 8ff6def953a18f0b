"""Photographs on disk: experiments.render writes one, tsjax.photo reads, checks and warps it,
tsjax.photo_plan records and draws moves on it, experiments.plan plans on it; every bad file
is one line naming it, exit 2, nothing written."""

import json
import os
import shutil

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from tsjax import camera, perception, photo, photo_plan, render  # noqa: E402
from tsjax.eval import networks  # noqa: E402
from tsjax.world import spec  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, "docs", "example_scene.json")
SIZE = (48, 64)  # the tiny preset's images


@pytest.fixture(scope="module")
def shot(tmp_path_factory):
  """A photograph folder of docs/example_scene.json by experiments.render at the tiny size,
  the poses as the file gives them (``_scene``)."""
  from experiments import render as cli
  out = tmp_path_factory.mktemp("shot") / "photo"
  assert cli.main(["--scene", SCENE, "--size", "48,64", "--no-settle", "--out", str(out)]) == 0
  return out


@pytest.fixture(scope="module")
def run(tmp_path_factory):
  return networks.untrained_run(str(tmp_path_factory.mktemp("run") / "run"), "tiny")


def _scene():
  return spec.load_scenes(SCENE)[0]


def test_render_writes_the_four_files_of_the_training_camera(shot):
  assert sorted(os.listdir(shot)) == ["camera.json", "depth.npy", "masks.png", "rgb.png"]
  obs = render.render(_scene(), SIZE)
  np.testing.assert_array_equal(photo.read_rgb(shot / "rgb.png"), obs.rgb)
  np.testing.assert_array_equal(np.load(shot / "depth.npy"), obs.depth)
  labels = cv2.imread(str(shot / "masks.png"), cv2.IMREAD_UNCHANGED)
  assert labels.dtype == np.uint16
  np.testing.assert_array_equal(labels, obs.seg.clip(0, None))
  cam = camera.load_camera(shot / "camera.json")
  want = camera.training_camera(SIZE)
  assert cam.size == SIZE and cam[2:6] == pytest.approx(want[2:6])
  np.testing.assert_allclose(cam.world_from_camera, want.world_from_camera)


def test_files_give_the_patch_scene_of_the_arrays(shot):
  """Perceived from the files (training camera, PyBullet) the scene is the one the closed
  loop perceives from the renderer's arrays, field for field: the same move follows."""
  obs = render.render(_scene(), SIZE)
  n = 5
  arrays = perception.observe(obs.rgb, obs.seg, n, 2, None, (12, 16), depth=obs.depth)
  got = photo.load_photo(shot / "rgb.png", size=SIZE)
  assert not got.warped and got.files.keys() == {"rgb", "masks", "depth", "camera"}
  files = perception.observe_masks(got.rgb, got.masks, n, 2, None, (12, 16), depth=got.depth)
  for a, b in zip(arrays, files):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_another_camera_is_warped_into_the_training_view(tmp_path):
  """Twice the pixels, moved 2 cm and turned 3° about its axis: after the warp the flat
  plate's mask matches the training camera's (IoU > 0.9), the image differs from the
  training render by a few grey levels, and depth at the table reads the table."""
  scene = _scene()
  cam = camera.moved(camera.training_camera(SIZE), (0.02, 0.0, 0.0), 3.0, 2.0)
  obs = render.render_camera(scene, cam)
  direct = render.render(scene, SIZE)
  masks = obs.seg[None] == np.arange(1, 6)[:, None, None]
  rgb, warped, depth = photo.warp(obs.rgb, masks, obs.depth, cam, camera.training_camera(SIZE))
  plate = direct.seg == 1
  iou = (warped[0] & plate).sum() / (warped[0] | plate).sum()
  assert iou > 0.9, iou
  assert np.abs(rgb.astype(int) - direct.rgb).mean() < 6
  table = (direct.seg == 0) & ~warped.any(0)
  np.testing.assert_allclose(depth[table], camera.HEIGHT, atol=2e-3)
  # Without the warp (the image taken as the training view) the plate would be off by
  # the 2 cm shift and the 3° turn: the warp is doing the work.
  naive = cv2.resize(masks[0].astype(np.uint8), SIZE[::-1],
                     interpolation=cv2.INTER_NEAREST).astype(bool)
  assert (naive & plate).sum() / (naive | plate).sum() < iou


def _other_camera_shot(tmp_path):
  """A photograph of the example scene by MuJoCo through a camera with twice the pixels,
  moved 2 cm and turned 3° about its axis (experiments.render)."""
  from experiments import render as render_cli
  cam_file = tmp_path / "cam.json"
  camera.save_camera(camera.moved(camera.training_camera(SIZE), (0.02, 0.0, 0.0), 3.0, 2.0),
                     cam_file)
  shot = tmp_path / "shot"
  assert render_cli.main(["--scene", SCENE, "--renderer", "mujoco", "--camera",
                          str(cam_file), "--no-settle", "--out", str(shot)]) == 0
  return shot, camera.load_camera(cam_file)


def _check_objects(objects, cam):
  assert [o["mask"] for o in objects] == [1, 2, 3, 4, 5]
  plate = objects[0]
  assert plate["table_xy"] == pytest.approx([-0.085, 0.0], abs=0.01)  # the spec's plate
  u, v, _ = camera.project_points(cam, np.array([-0.085, 0.0, 0.0]))
  assert plate["pixel"] == pytest.approx([u, v], abs=2.0)  # in the 2× image's pixels


def test_a_record_of_moves_on_a_photo_from_another_camera(tmp_path):
  """The default-run version of the end-to-end test below: the photograph read, warped and
  a plan's record made for given moves (no networks)."""
  shot, cam = _other_camera_shot(tmp_path)
  got = photo.load_photo(shot / "rgb.png", size=SIZE)
  assert got.warped and got.camera.size == (96, 128) and got.rgb.shape == SIZE + (3,)
  grid = (12, 16)
  rec = photo_plan.plan_record(got, 0.5, [(0, 6, 8, 1), (0, 2, 3, 0)], [0.6, 0.7], 2, grid)
  _check_objects(rec["objects"], cam)
  first, second = rec["moves"]
  assert first["to_table_xy"] == pytest.approx(camera.cell_to_table(6, 8, SIZE, grid),
                                               abs=1e-4)
  u, v, _ = camera.project_points(cam, np.array(first["to_table_xy"] + [0.0]))
  assert first["to_pixel"] == pytest.approx([u, v], abs=0.02)
  # The second move turns the plate from bin 1 (90°) to bin 0: by 90°, either way round.
  assert abs(second["rotation_deg"]) == pytest.approx(90.0)
  image = photo_plan.draw_plan(photo.read_rgb(shot / "rgb.png"), rec)
  assert image.shape[1] >= 640 and image.dtype == np.uint8


@pytest.mark.slow
def test_plan_end_to_end_on_a_photo_from_another_camera(tmp_path, run):
  from experiments import plan as cli
  shot, cam = _other_camera_shot(tmp_path)
  out = tmp_path / "plan"
  assert cli.main(["--run", run, "--rgb", str(shot / "rgb.png"), "--method", "random",
                   "--steps", "2", "--out", str(out)]) == 0
  assert sorted(os.listdir(out)) == ["plan.json", "plan.png", "predicted_1.png",
                                     "predicted_2.png"]
  rec = json.loads((out / "plan.json").read_text())
  assert list(rec) == ["score", "objects", "moves", "config", "provenance"]
  assert rec["config"]["warped"] and rec["config"]["camera"]["width"] == 128
  _check_objects(rec["objects"], cam)
  assert len(rec["moves"]) == 2
  for m in rec["moves"]:
    x, y = m["to_table_xy"]
    assert -0.3 <= x <= 0.3 and -0.4 <= y <= 0.4
    assert set(m) >= {"object", "to_pixel", "to_table_xy", "rotation_deg", "predicted_score"}
  assert cv2.imread(str(out / "plan.png")).shape[1] >= 640
  assert cv2.imread(str(out / "predicted_1.png")).shape[:2] == SIZE
  assert rec["provenance"]["command"].startswith("python -m experiments.plan --run")


@pytest.mark.slow
def test_plan_from_files_makes_the_closed_loops_first_move(tmp_path, run):
  """experiments.plan on experiments.render's files (training camera, PyBullet, settled as
  the closed loop settles) plays the move experiments.tidy's first step plays, same seed."""
  from experiments import plan as cli
  from experiments import render as render_cli
  from tsjax import config as config_lib
  from tsjax.eval import closed_loop
  shot = tmp_path / "shot"
  assert render_cli.main(["--scene", SCENE, "--size", "48,64", "--out", str(shot)]) == 0
  small = ["--K", "8", "--C", "4", "--root-samples", "8"]
  out = tmp_path / "plan"
  assert cli.main(["--run", run, "--rgb", str(shot / "rgb.png"), "--out", str(out)]
                  + small) == 0
  move = json.loads((out / "plan.json").read_text())["moves"][0]
  plan = config_lib.override(config_lib.search_tuned(), [
      ("search.num_simulations", 8), ("search.num_candidates", 4),
      ("search.root_samples", 8)])
  episode, _ = closed_loop.tidy_scene(run, SCENE, plan=plan, max_steps=1)
  assert episode.frames[0].action == (move["object"], *move["cell"], move["bin"])


def _copy(shot, tmp_path):
  dst = tmp_path / "in"
  shutil.copytree(shot, dst)
  return dst


def _bad_cases(shot, tmp_path):
  """(args, the file the message must name, a phrase of it) per bad input."""
  d = _copy(shot, tmp_path)
  labels = cv2.imread(str(d / "masks.png"), cv2.IMREAD_UNCHANGED)
  cases = []

  def case(name, args, file, phrase):
    cases.append(pytest.param(args, file, phrase, id=name))

  case("missing", ["--rgb", str(d / "nope.png")], d / "nope.png", "no such file")
  (d / "text.png").write_text("not an image")
  case("unreadable", ["--rgb", str(d / "text.png"), "--masks", str(d / "masks.png")],
       d / "text.png", "not an image")
  small = d / "small.png"
  cv2.imwrite(str(small), labels[:24, :32])
  case("masks_size", ["--rgb", str(d / "rgb.png"), "--masks", str(small)], small,
       "24×32, but the image is 48×64")
  gap = d / "gap.png"
  cv2.imwrite(str(gap), np.where(labels == 2, 0, labels).astype(np.uint16))
  case("empty_label", ["--rgb", str(d / "rgb.png"), "--masks", str(gap)], gap,
       "object 2 is empty")
  folder = d / "folder"
  folder.mkdir()
  for k in range(1, 4):
    cv2.imwrite(str(folder / f"m{k}.png"), (labels == k).astype(np.uint8) * 255)
  cv2.imwrite(str(folder / "m4.png"), np.zeros(SIZE, np.uint8))
  case("empty_file", ["--rgb", str(d / "rgb.png"), "--masks", str(folder)],
       folder / "m4.png", "the mask is empty")
  lap = d / "overlap"
  lap.mkdir()
  cv2.imwrite(str(lap / "a.png"), (labels == 1).astype(np.uint8) * 255)
  cv2.imwrite(str(lap / "b.png"), ((labels == 1) | (labels == 2)).astype(np.uint8) * 255)
  case("overlap", ["--rgb", str(d / "rgb.png"), "--masks", str(lap)], lap / "b.png",
       "overlaps")
  many = d / "many.png"
  crowd = labels.copy()
  crowd[0, :13] = np.arange(1, 14)  # 13 labels (5 objects plus 8 one-pixel ones)
  cv2.imwrite(str(many), crowd)
  case("too_many", ["--rgb", str(d / "rgb.png"), "--masks", str(many)], many,
       "13 objects, more than the maximum of 12")
  depth = d / "depth_t.npy"
  np.save(depth, np.ones((64, 48), np.float32))
  case("depth_shape", ["--rgb", str(d / "rgb.png"), "--depth", str(depth)], depth,
       "depth of shape (64, 48)")
  cam = json.loads((d / "camera.json").read_text())
  nofx = d / "nofx.json"
  nofx.write_text(json.dumps({k: v for k, v in cam.items() if k != "fx"}))
  case("camera_key", ["--rgb", str(d / "rgb.png"), "--camera", str(nofx)], nofx,
       "missing key 'fx'")
  flat = d / "flat.json"
  flat.write_text(json.dumps(dict(cam, world_from_camera=[[1, 0, 0, 0], [0, 1, 0, 0],
                                                          [0, 0, 0, 1.2], [0, 0, 0, 1]])))
  case("camera_singular", ["--rgb", str(d / "rgb.png"), "--camera", str(flat)], flat,
       "singular")
  big = d / "big.json"
  big.write_text(json.dumps(dict(cam, width=128, height=96)))
  case("camera_size", ["--rgb", str(d / "rgb.png"), "--camera", str(big)], big,
       "96×128 pixels")
  alone = tmp_path / "alone"
  alone.mkdir()
  shutil.copy(d / "rgb.png", alone / "rgb.png")
  case("no_masks", ["--rgb", str(alone / "rgb.png")], alone / "rgb.png", "no masks")
  return cases


@pytest.fixture(scope="module")
def bad(shot, tmp_path_factory):
  return {p.id: p.values for p in _bad_cases(shot, tmp_path_factory.mktemp("bad"))}


@pytest.mark.parametrize("name", ["missing", "unreadable", "masks_size", "empty_label",
                                  "empty_file", "overlap", "too_many", "depth_shape",
                                  "camera_key", "camera_singular", "camera_size", "no_masks"])
def test_plan_refuses_bad_files_in_one_line_naming_the_file(name, bad, tmp_path, capsys):
  from experiments import plan as cli
  args, file, phrase = bad[name]
  out = tmp_path / "out"
  assert cli.main(["--run", str(tmp_path), "--out", str(out)] + args) == 2
  err = capsys.readouterr().err
  assert err.count("\n") == 1 and "Traceback" not in err, err
  assert f"plan: {file}: " in err and phrase in err, err
  assert not out.exists()


def test_render_refuses_bad_input(tmp_path, capsys):
  from experiments import render as cli
  out = tmp_path / "out"
  cam = tmp_path / "cam.json"
  camera.save_camera(camera.training_camera(SIZE)._replace(fx=-1.0), cam)
  empty = tmp_path / "empty.json"
  empty.write_text(json.dumps({"environment": "dining", "objects": []}))
  far = tmp_path / "far.json"  # a camera 3 m to the side sees past the table
  camera.save_camera(camera.moved(camera.training_camera(SIZE), (3.0, 0.0, 0.0)), far)
  for args, needle in ((["--scene", SCENE, "--camera", str(cam)], "focal lengths must be"),
                       (["--scene", str(empty)], "no objects"),
                       (["--scene", SCENE, "--index", "3"], "no scene 3"),
                       (["--scene", SCENE, "--camera", str(far)], f"{far}: the camera sees past")):
    assert cli.main(args + ["--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err, err
    assert not out.exists()


def test_depth_png_in_millimetres_and_holes(tmp_path):
  png = tmp_path / "d.png"
  mm = np.full(SIZE, 1200, np.uint16)
  mm[0, 0] = 0
  cv2.imwrite(str(png), mm)
  d = photo.read_depth(png, SIZE)
  assert d.dtype == np.float32 and d[1, 1] == pytest.approx(1.2) and d[0, 0] == 0
  with pytest.raises(photo.PhotoError, match="16-bit single-channel"):
    cv2.imwrite(str(tmp_path / "e.png"), mm.astype(np.uint8))
    photo.read_depth(tmp_path / "e.png", SIZE)
