import json
import os
import re

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from tsjax import render  # noqa: E402
from tsjax.world import bounds, objects, physics, spec  # noqa: E402
from tsjax.world.scene import PlacedObject  # noqa: E402
from tsjax.world.spec import SpecError  # noqa: E402


def _dining():
  return {
      "environment": "dining",
      "table": {"x": [-0.3, 0.3], "y": [-0.4, 0.4]},
      "objects": [
          {"category": "plate", "x": 0.0, "y": 0.0, "yaw": 0},
          {"category": "fork", "size": 2, "color": "red", "x": 0.0, "y": 0.17, "yaw": 0},
          {"category": "knife", "x": 0.0, "y": -0.17, "yaw": 0},
          {"category": "cup", "instance": 3, "size": 1.1, "x": 0.2, "y": -0.25, "yaw": 45},
          {"category": "glass", "color": [0.1, 0.2, 0.9], "x": -0.2, "y": 0.25, "yaw": 0},
      ],
  }


def _write(tmp_path, data, name="scene.json"):
  path = tmp_path / name
  path.write_text(data if isinstance(data, str) else json.dumps(data))
  return path


def test_build_scene_from_spec():
  scene = spec.scene_from_spec(_dining())
  assert scene.environment == "dining" and len(scene.objects) == 5
  fork = scene.objects[1]
  assert fork.instance.instance_id == 2 and fork.x == 0.0 and fork.y == 0.17 and fork.yaw == 0
  assert fork.instance.parts[0].rgba[:3] == objects.COLORS["red"]
  cup = scene.objects[3]
  base = objects.get_instance("cup", 3)
  assert cup.instance.footprint[0] == pytest.approx(1.1 * base.footprint[0])
  assert scene.objects[0].instance == objects.get_instance("plate", 0)  # default instance 0
  assert scene.objects[4].instance.parts[0].rgba == (0.1, 0.2, 0.9, 1.0)


def test_round_trip():
  scene = spec.scene_from_spec(_dining())
  back = spec.scene_from_spec(json.loads(json.dumps(spec.scene_to_spec(scene))))
  assert back == scene
  d = spec.scene_to_spec(scene)
  assert d["objects"][1]["color"] == "red" and d["objects"][1]["size"] == 2
  assert d["objects"][3]["instance"] == 3 and d["objects"][3]["size"] == pytest.approx(1.1)


def test_load_one_and_many(tmp_path):
  one = spec.load_scenes(_write(tmp_path, _dining()))
  assert len(one) == 1
  second = dict(_dining(), environment="mixed")
  many = spec.load_scenes(_write(tmp_path, {"scenes": [_dining(), second]}, "many.json"))
  assert [s.environment for s in many] == ["dining", "mixed"]
  out = tmp_path / "out.json"
  spec.dump_scenes(many, out)
  assert spec.load_scenes(out) == many


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d["objects"][3].update(category="frok"),
     r"""scene 0, object 3 \("frok"\): unknown category 'frok' \(did you mean 'fork'\?\)"""),
    (lambda d: d.update(environment="kitchen"), r"scene 0: unknown environment 'kitchen'"),
    (lambda d: d["objects"][2].update(x=0.29),
     r'scene 0, object 2 \("knife"\): off the table'),
    (lambda d: d["objects"][1].update(y=0.14),
     r'scene 0, object 1 \("fork"\): overlaps object 0 \("plate"\)'),
    (lambda d: d["objects"][0].pop("x"), r'scene 0, object 0 \("plate"\): missing key \'x\''),
    (lambda d: d["objects"][0].update(yaw="north"),
     r"object 0 \(\"plate\"\): 'yaw' must be a finite number"),
    (lambda d: d["objects"][0].update(category=3), r'"category" must be a string'),
    (lambda d: d["objects"][1].update(size=9), r'object 1 \("fork"\): instance id must be'),
    (lambda d: d["objects"][1].update(size=5.0), r'"size" must be an instance id or a scale'),
    (lambda d: d["objects"][1].update(size=True), r'"size" must be an instance id or a scale'),
    (lambda d: d["objects"][1].update(color="rouge"), r"unknown colour 'rouge'"),
    (lambda d: d["objects"][1].update(color=[1, 2, 3]), r'"color" must be a colour name'),
    (lambda d: d["objects"][1].update(colour="red"), r"unknown key 'colour'"),
    (lambda d: d.pop("objects"), r"scene 0: missing key 'objects'"),
    (lambda d: d.update(objects={"category": "plate"}), r'"objects" must be a list'),
    (lambda d: d.update(table={"x": [0.3, -0.3], "y": [-0.4, 0.4]}), r"table x must be"),
    (lambda d: d.update(table={"x": [-0.5, 0.5], "y": [-0.4, 0.4]}), r"leaves the camera view"),
    (lambda d: d["objects"].append("cup"), r"object 5: an object must be a JSON object"),
    (lambda d: d.update(objects=[]), r"scene 0: no objects \(a scene to tidy needs at least"),
])
def test_each_error_names_the_problem(tmp_path, mutate, message):
  data = _dining()
  mutate(data)
  with pytest.raises(SpecError, match=message):
    spec.scene_from_spec(data)
  path = _write(tmp_path, data)
  full = message if message.startswith("scene") else "scene 0.*" + message
  with pytest.raises(SpecError, match=re.escape(f"{path}: ") + full):
    spec.load_scenes(path)


def test_off_the_table_is_judged_on_the_body_not_the_footprint_box():
  """A plate turned by 45° with its rim 1 mm inside the edge x = 0.3: its footprint box's
  corner passes the edge by more than 2 cm, and the spec is accepted (the body is on the
  table); with its rim 1 mm past the edge it is refused, naming the plate."""
  plate = objects.get_instance("plate", 0)
  rim = bounds.body_points(PlacedObject(plate, 0.0, 0.0, 45.0))[:, 0].max()
  box = physics.footprint_polygon(PlacedObject(plate, 0.0, 0.0, 45.0))[:, 0].max()
  assert box > rim + 0.02

  def one_plate(x):
    return {"environment": "dining", "objects": [
        {"category": "plate", "x": x, "y": 0.0, "yaw": 45}]}

  x_on = 0.3 - rim - 0.001
  assert physics.footprint_polygon(PlacedObject(plate, x_on, 0.0, 45.0))[:, 0].max() > 0.3
  assert spec.scene_from_spec(one_plate(x_on)).objects[0].x == x_on
  with pytest.raises(SpecError, match=r'scene 0, object 0 \("plate"\): off the table '
                                      r'\(body x \[.*, 0\.301\]'):
    spec.scene_from_spec(one_plate(0.3 - rim + 0.001))


def test_too_many_objects(tmp_path):
  data = {"environment": "office", "objects": [
      {"category": "pen", "x": -0.25 + 0.05 * k, "y": 0.0, "yaw": 90} for k in range(11)]}
  assert len(spec.scene_from_spec(data).objects) == 11
  with pytest.raises(SpecError, match=r'scene 0, object 10 \("pen"\): more than the maximum '
                                      r'of 10 objects'):
    spec.load_scenes(_write(tmp_path, data), max_objects=10)


def test_file_errors(tmp_path):
  with pytest.raises(SpecError, match="not valid JSON \\(line 1 column"):
    spec.load_scenes(_write(tmp_path, '{"environment": "dining",, }'))
  with pytest.raises(SpecError, match="cannot read"):
    spec.load_scenes(tmp_path / "missing.json")
  with pytest.raises(SpecError, match="a scene must be a JSON object"):
    spec.load_scenes(_write(tmp_path, "[1, 2]"))
  with pytest.raises(SpecError, match=r'scene 1: missing key \'environment\''):
    spec.load_scenes(_write(tmp_path, {"scenes": [_dining(), {"objects": []}]}))
  with pytest.raises(SpecError, match='"scenes" must be a non-empty list'):
    spec.load_scenes(_write(tmp_path, {"scenes": []}))
  binary = tmp_path / "photo.png"
  binary.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe")
  with pytest.raises(SpecError, match=re.escape(f"{binary}: not UTF-8 text (byte ")):
    spec.load_scenes(binary)


@pytest.mark.parametrize("backend", ["pybullet", "mujoco"])
def test_render_a_spec_scene(backend):
  scene = spec.scene_from_spec(_dining())
  obs = render.render(scene, backend=backend)
  assert set(np.unique(obs.seg).tolist()) == {0, 1, 2, 3, 4, 5}
  fork = obs.rgb[obs.seg == 2].mean(0)
  assert fork[0] > fork[1] + 60 and fork[0] > fork[2] + 60  # the red fork
  glass = obs.rgb[obs.seg == 5].mean(0)
  assert glass[2] > glass[0] + 40  # the blue glass
