"""Planning from photographs of a moved camera (``tsjax.eval.photos``, experiments.photo_check)
on an untrained tiny run: the files are written, read back, warped and planned."""

import dataclasses
import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from tsjax.eval import networks, photos  # noqa: E402

SMALL = ["--env", "coffee", "--scenarios", "1", "--K", "4", "--C", "2", "--root-samples", "0"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
  return networks.untrained_run(str(tmp_path_factory.mktemp("run") / "run"), "tiny")


def test_on_table():
  assert photos.on_table([0.0, 0.0]) and photos.on_table([0.3, -0.4])
  assert not photos.on_table([0.31, 0.0]) and not photos.on_table(None)


def test_a_moved_camera_s_photograph_is_warped_and_planned(run, tmp_path):
  """With the hand check: the photograph's grasps come from its masks and depth, as the
  closed loop's come from its observation."""
  from experiments import photo_check
  out = tmp_path / "check.json"
  assert photo_check.main(["--run", run, "--out", str(out), "--hand-check"] + SMALL) == 0
  res = json.loads(out.read_text())
  assert res["config"]["plan"]["search"]["hand_check"] is True
  (row,) = res["scenes"]
  assert row["env"] == "coffee" and row["warped"] and row["objects"] >= 2
  assert res["config"]["camera"] == {"shift_m": [0.02, 0.0, 0.0], "roll_deg": 3.0,
                                     "scale": 2.0, "size": [96, 128]}
  assert res["config"]["renderer"] == "mujoco"
  if row["move"] is None:
    assert not row["raised"] and not row["on_table"]
  else:
    assert row["raised"] == (row["predicted_score"] > row["score"])
    assert row["on_table"] == photos.on_table(row["move"]["to_table_xy"])
  assert res["raised_rate"] == float(row["raised"])


def test_the_hand_check_needs_the_depth(run):
  import numpy as np
  from tsjax import config as config_lib
  from tsjax.eval import open_loop
  from tsjax.eval.errors import EvaluationError
  nets = networks.Networks(run)
  plan = config_lib.search_tuned()
  plan = dataclasses.replace(plan, search=dataclasses.replace(plan.search, hand_check=True))
  masks = np.zeros((1,) + tuple(nets.size), bool)
  masks[0, 10:20, 10:20] = True
  with pytest.raises(EvaluationError, match="--hand-check needs the image's depth"):
    open_loop.plan_moves(nets, np.zeros(tuple(nets.size) + (3,), np.uint8), masks, None,
                         plan=plan)


def test_bad_input_is_one_line_and_writes_nothing(run, tmp_path, capsys):
  from experiments import photo_check
  out = tmp_path / "check.json"
  for extra, needle in ((["--env", "kitchen"], "kitchen"), (["--scenarios", "0"], "--scenarios")):
    assert photo_check.main(["--run", run, "--out", str(out)] + extra) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err, err
  assert not out.exists()
