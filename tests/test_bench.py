"""The benchmark's device figures: ``python -m experiments.bench --preset P`` (a GPU session
runs ``--preset paper``), here at the tiny preset."""

import json
import os
import sys

import pytest

from experiments import bench
from experiments.benchmarks import host_memory, memory
from tsjax import config as config_lib


def test_planning_memory_per_tree_from_the_compiled_search():
  """The compact planning state (uint8, patches cut to size) is at most a quarter of the
  float32 scene perception makes; a tree's share of the temporaries comes on top, and the
  fixed part (one chunk's network workspace) does not count per tree."""
  out = memory.measure((48, 64), 8, config_lib.policy_tiny(), b=4, k=8, max_batch=4,
                       unchunked=False)
  assert out["memory.scene_bytes_per_tree"] * 4 <= out["memory.float_scene_bytes_per_tree"]
  assert out["memory.temp_bytes_per_tree"] > 0 and out["memory.temp_bytes_fixed"] > 0
  assert abs(out["memory.plan_bytes_per_tree"] - out["memory.scene_bytes_per_tree"]
             - out["memory.temp_bytes_per_tree"]) <= 1
  fits = (80e9 - out["memory.temp_bytes_fixed"]) / out["memory.plan_bytes_per_tree"]
  assert abs(out["memory.trees_per_80gb"] - fits) <= 1
  assert out["memory.patch"] < 32  # the tiny preset's default side at 48×64


@pytest.mark.slow
def test_bench_preset_reports_the_scale_figures(capsys):
  assert bench.main(["--preset", "tiny", "--quick", "--json", "--no-compile-cache"]) == 0
  out = json.loads(capsys.readouterr().out)
  assert out["scale.preset"] == "tiny" and out["scale.size"] == "48x64"
  for key in ("scale.scorer.infer_img_per_s", "scale.scorer.train_img_per_s",
              "scale.policy.steps_per_s", "scale.search.sims_per_s"):
    assert out[key] > 0, key
  assert "scale.memory.peak_bytes" in out  # None on CPU: the backend keeps no statistics
  assert out["memory.plan_bytes_per_tree"] < out["memory.unchunked_plan_bytes_per_tree"]


def test_host_memory_stage_peaks_follow_the_stages_done():
  """Each sample counts for the stage running when it was taken: the one after those done
  (the first before any is done), "end" after the last."""
  samples = [(0, 5), (0, 9), (1, 4), (1, 7), (2, 3), (3, 8)]
  assert host_memory.stage_peaks(samples, ["data", "scorer", "policy"]) == {
      "data": 9, "scorer": 7, "policy": 3, "end": 8}


def test_host_memory_line_fit():
  """Two sizes: the line through them. Three: y = 10 + 2x plus residuals +3, -6, +3 over
  x = 0, 1, 2, which are orthogonal to 1 and to x, so the fit is the line itself (mean y 12
  at mean x 1: intercept 12 - 2 = 10)."""
  assert host_memory.fit_line([160, 480], [1000.0, 1320.0]) == pytest.approx((1.0, 840.0))
  slope, intercept = host_memory.fit_line([0, 1, 2], [10 + 3, 12 - 6, 14 + 3])
  assert slope == pytest.approx(2.0) and intercept == pytest.approx(10.0)
  with pytest.raises(ValueError, match="two distinct"):
    host_memory.fit_line([160, 160], [1.0, 2.0])


def test_host_memory_refuses_fewer_than_two_sizes(capsys):
  with pytest.raises(SystemExit, match="two or more distinct"):
    host_memory.main(["--trajectories", "32,32"])
  with pytest.raises(SystemExit):
    host_memory.main(["--trajectories", "32,x"])
  assert "comma-separated" in capsys.readouterr().err


def test_host_memory_attributes_a_peak_to_the_stage_that_made_it(tmp_path):
  """A job that holds 300 MB only while its second stage runs (it writes ``metrics.json``
  as the main job does): that stage's peak is 300 MB above the others'."""
  script = (
      "import json, os, sys, time\n"
      "import numpy as np\n"
      "run = sys.argv[1]\n"
      "def done(names):\n"
      "  tmp = os.path.join(run, 'm.tmp')\n"
      "  json.dump({'stages_done': names}, open(tmp, 'w'))\n"
      "  os.replace(tmp, os.path.join(run, 'metrics.json'))\n"
      "time.sleep(1.0); done(['a'])\n"
      "x = np.ones(300 * 2**20 // 8); time.sleep(1.5); del x; done(['a', 'b'])\n"
      "time.sleep(1.0); done(['a', 'b', 'c'])\n")
  got = host_memory.peak_rss([sys.executable, "-c", script, str(tmp_path)], str(tmp_path),
                             dict(os.environ), str(tmp_path))
  peaks = got["stages"]
  assert set(peaks) <= {"a", "b", "c", "end"} and {"a", "b", "c"} <= set(peaks)
  assert peaks["b"] - max(peaks["a"], peaks["c"]) > 250 * 2**20
  assert got["anon"] == max(peaks.values())
