"""The Markdown table of a summary, and the files written beside a results JSON."""

import json
import os

from tsjax.eval import metrics, report


RECORD = {"method": "tsmcts", "env": "coffee", "scene": "s", "success": True,
          "judge_success": True, "final_score": 0.9, "judge_score": 0.8, "steps": 3,
          "collisions": 0, "out_of_workspace": 0,
          "final_objects": [{"category": "cup", "x": 0.1, "y": -0.2, "yaw": 30.0}]}


def test_markdown_table_and_files(tmp_path):
  eps = [RECORD, {**RECORD, "env": "dining", "success": False, "final_score": 0.4,
                  "judge_score": 0.3},
         {**RECORD, "method": "random", "success": False, "judge_success": False,
          "final_score": 0.3, "judge_score": 0.2}]
  res = metrics.results(eps)
  table = report.markdown_table(res["summary"])
  lines = table.strip().split("\n")
  assert lines[0].startswith("| method | env | success |")
  assert len(lines) == 2 + 3 + 1  # header, rule, 3 groups, tsmcts's average row
  assert "| tsmcts | coffee | 100.0 % |" in table
  assert "| tsmcts | average | 50.0 % | – |" in table
  assert "| random | coffee | 0.0 % |" in table
  out = tmp_path / "res.json"
  assert report.write_results(out, res) == table
  assert json.loads(out.read_text()) == res
  assert (tmp_path / "res.md").read_text() == table
  assert sorted(os.listdir(tmp_path)) == ["res.json", "res.md"]


def test_paths_beside_a_results_file():
  assert report.markdown_path("out/r.json") == "out/r.md"
  assert report.markdown_path("out/r") == "out/r.md"
  assert report.sweep_heatmap_paths("out/s.json", (4, 16)) == {4: "out/s_K4.png",
                                                               16: "out/s_K16.png"}
  assert report.sweep_heatmap_paths("out/s", (8,)) == {8: "out/s_K8.png"}
