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


def test_an_arm_s_results_table_shows_how_its_moves_went(tmp_path):
  move = {"score": 0.5, "judge": 0.5, "action": [0, 1, 1, 0], "predicted": 0.6,
          "execution": {"reason": "ok", "grasp": "rim", "teleported": False,
                        "position_error": 0.005, "yaw_error": 1.5}}
  missed = {**move, "execution": {**move["execution"], "reason": "grasp_missed",
                                  "position_error": None, "yaw_error": None}}
  res = metrics.results([{**RECORD, "trace": [move, move, missed]}],
                        config={"executor": "panda"})
  table = report.write_results(tmp_path / "arm.json", res)
  assert "| tsmcts | 2 | 1 (50.0 %) | 1 | 0 | 0 | 0 | 0 | 0.00 | 0 | 5.0 / 5.0 | 1.5 / 1.5 |" \
      in table
  teleport = metrics.results([RECORD], config={"executor": "teleport"})
  assert "as planned" not in report.write_results(tmp_path / "t.json", teleport)


def test_paths_beside_a_results_file():
  assert report.markdown_path("out/r.json") == "out/r.md"
  assert report.markdown_path("out/r") == "out/r.md"
  assert report.sweep_heatmap_paths("out/s.json", (4, 16)) == {4: "out/s_K4.png",
                                                               16: "out/s_K16.png"}
  assert report.sweep_heatmap_paths("out/s", (8,)) == {8: "out/s_K8.png"}
