"""Metrics, the results JSON of DESIGN.md, the Markdown table and the CLI's bad input."""

import json
import os
import subprocess
import sys

import pytest

from tsjax import names
from tsjax import evaluate

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _episode(method="tsmcts", env="coffee", success=True, judge=True, score=0.9, steps=3,
             collisions=0, scene="s"):
  return {"method": method, "env": env, "scene": scene, "success": success,
          "judge_success": judge, "final_score": score, "judge_score": score - 0.1,
          "steps": steps, "collisions": collisions, "out_of_workspace": 0,
          "final_objects": [{"category": "cup", "x": 0.1, "y": -0.2, "yaw": 30.0}]}


def test_wilson_ci_hand_values():
  # k = 8, n = 10, z = 1.96: p = 0.8, z²/n = 0.38416, centre = (0.8 + 0.19208) / 1.38416
  # = 0.71682, half = 1.96·sqrt(0.016 + 0.0009604) / 1.38416 = 0.18441.
  lo, hi = evaluate.wilson_ci(8, 10)
  assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
  lo, hi = evaluate.wilson_ci(0, 10)  # upper bound z²/(n + z²) = 3.8416 / 13.8416
  assert lo == 0.0 and hi == pytest.approx(0.27753, abs=1e-4)
  assert evaluate.wilson_ci(0, 0) == (0.0, 1.0)
  with pytest.raises(evaluate.EvaluationError):
    evaluate.wilson_ci(3, 2)


def test_summary_numbers_and_keys():
  eps = [_episode(success=True, judge=False, score=0.9, steps=2, collisions=1),
         _episode(success=False, judge=True, score=0.5, steps=10),
         _episode(success=True, judge=True, score=1.0, steps=4),
         _episode(env="dining", success=False, judge=False, score=0.2, steps=10)]
  res = evaluate.results(eps)
  assert list(res) == ["summary", "episodes"]
  s = res["summary"]["tsmcts"]["coffee"]
  assert list(s) == list(evaluate.SUMMARY_KEYS) == [
      "success_rate", "success_ci", "judge_success_rate", "tidiness", "length", "collisions"]
  assert s["success_rate"] == pytest.approx(2 / 3)
  assert s["judge_success_rate"] == pytest.approx(2 / 3)
  assert s["tidiness"] == pytest.approx(0.8)
  assert s["length"] == pytest.approx(3.0)  # over the successful episodes only
  assert s["collisions"] == pytest.approx(1 / 3)
  assert s["success_ci"] == pytest.approx(list(evaluate.wilson_ci(2, 3)))
  assert res["summary"]["tsmcts"]["dining"]["length"] is None
  assert list(res["episodes"][0]) == [
      "method", "env", "scene", "success", "judge_success", "final_score", "judge_score",
      "steps", "collisions", "out_of_workspace", "final_objects"]
  assert list(res["episodes"][0]["final_objects"][0]) == ["category", "x", "y", "yaw"]
  with pytest.raises(evaluate.EvaluationError, match="final_objects"):
    evaluate.results([{k: v for k, v in _episode().items() if k != "final_objects"}])


def test_markdown_table_and_files(tmp_path):
  eps = [_episode(), _episode(env="dining", success=False, score=0.4),
         _episode(method="random", success=False, judge=False, score=0.3)]
  res = evaluate.results(eps)
  table = evaluate.markdown_table(res["summary"])
  lines = table.strip().split("\n")
  assert lines[0].startswith("| method | env | success |")
  assert len(lines) == 2 + 3 + 1  # header, rule, 3 groups, tsmcts's average row
  assert "| tsmcts | coffee | 100.0 % |" in table
  assert "| tsmcts | average | 50.0 % | – |" in table
  assert "| random | coffee | 0.0 % |" in table
  out = tmp_path / "res.json"
  assert evaluate.write_results(out, res) == table
  assert json.loads(out.read_text()) == res
  assert (tmp_path / "res.md").read_text() == table
  assert sorted(os.listdir(tmp_path)) == ["res.json", "res.md"]


def test_names_import_no_jax():
  code = "import sys, tsjax.names; sys.exit('jax' in sys.modules)"
  assert subprocess.run([sys.executable, "-c", code], cwd=ROOT).returncode == 0

def test_parse_list():
  assert evaluate.parse_list("all", names.METHODS, "method") == names.METHODS
  assert evaluate.parse_list("random, tsmcts", names.METHODS, "method") == (
      "random", "tsmcts")
  with pytest.raises(evaluate.EvaluationError, match="unknown method 'mcts'"):
    evaluate.parse_list("tsmcts,mcts", names.METHODS, "method")


def test_cli_bad_scene_file(tmp_path, capsys):
  from experiments import evaluate as cli
  run = tmp_path / "run"
  run.mkdir()
  bad = tmp_path / "bad.json"
  bad.write_text(json.dumps({"environment": "dining", "objects": [
      {"category": "plate", "x": 0.0, "y": 0.0, "yaw": 0.0},
      {"category": "frok", "x": 0.1, "y": 0.2, "yaw": 0.0}]}))
  out = tmp_path / "out.json"
  code = cli.main(["--run", str(run), "--scenes", str(bad), "--out", str(out)])
  err = capsys.readouterr().err
  assert code == 2
  assert err.count("\n") == 1 and "frok" in err and "Traceback" not in err
  assert not out.exists() and not (tmp_path / "out.md").exists()
  code = cli.main(["--run", str(tmp_path / "nope"), "--out", str(out)])
  assert code == 2 and "no such run folder" in capsys.readouterr().err
  code = cli.main(["--run", str(run), "--methods", "tsmcts,best", "--out", str(out)])
  assert code == 2 and "unknown method 'best'" in capsys.readouterr().err
  assert not out.exists()


def test_cli_bad_input_exit_status(tmp_path):
  bad = tmp_path / "bad.json"
  bad.write_text("{not json")
  out = tmp_path / "o.json"
  proc = subprocess.run(
      [sys.executable, "-m", "experiments.evaluate", "--run", str(tmp_path), "--scenes",
       str(bad), "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=120)
  assert proc.returncode == 2
  lines = [l for l in proc.stderr.splitlines() if not l.startswith("pybullet build time")]
  assert len(lines) == 1 and "not valid JSON" in lines[0], proc.stderr
  assert not out.exists()


def test_bad_stop_threshold_and_fallback_are_refused_before_running(tmp_path):
  for kwargs, needle in (({"stop_xi": 0.5}, "--stop-xi"), ({"fallback": "drop"}, "fallback"),
                         ({"root_samples": 8, "simulations": 64}, "--root-samples"),
                         ({"pessimism": -1.0}, "--pessimism"),
                         ({"leaves_per_step": 3, "simulations": 64}, "--W"),
                         ({"final_move": "best"}, "--final-move"), ({"c": -1.0}, "--c"),
                         ({"lam": 1.5}, "--lam")):
    with pytest.raises(evaluate.EvaluationError, match=needle):
      evaluate.evaluate_run(str(tmp_path / "missing"), methods="random", **kwargs)


@pytest.mark.slow
def test_evaluate_end_to_end_on_an_untrained_tiny_run(tmp_path):
  from experiments import evaluate as cli
  run = evaluate.untrained_run(str(tmp_path / "run"), "tiny")
  out = tmp_path / "res.json"
  assert cli.main(["--run", run, "--env", "coffee,mixed", "--scenarios", "1", "--K", "4",
                   "--max-steps", "2", "--methods", "tsmcts,random", "--out", str(out)]) == 0
  res = json.loads(out.read_text())
  assert set(res["summary"]) == {"tsmcts", "random"}
  assert set(res["summary"]["tsmcts"]) == {"coffee", "mixed"}
  assert len(res["episodes"]) == 4
  for e in res["episodes"]:
    assert list(e) == list(evaluate.EPISODE_KEYS + evaluate.EPISODE_EXTRA_KEYS)
    assert 0 <= e["steps"] <= 2 and len(e["trace"]) == e["steps"] + 1
  assert (tmp_path / "res.md").exists()
  # A method's episodes depend on the seed, not on which other methods run beside it.
  alone = evaluate.evaluate_run(run, envs="coffee,mixed", scenarios=1, simulations=4,
                                max_steps=2, methods="random")
  assert alone["episodes"] == [e for e in res["episodes"] if e["method"] == "random"]


@pytest.mark.slow
def test_tidy_and_sweep_end_to_end(tmp_path):
  from experiments import sweep, tidy
  run = evaluate.untrained_run(str(tmp_path / "run"), "tiny")
  scene = tmp_path / "scene.json"
  scene.write_text(json.dumps({"environment": "office", "objects": [
      {"category": "book", "x": 0.1, "y": 0.1, "yaw": 20},
      {"category": "mug", "x": -0.1, "y": -0.2, "yaw": 0}]}))
  out = tmp_path / "tidy"
  assert tidy.main(["--run", run, "--scene", str(scene), "--out", str(out), "--K", "4",
                    "--max-steps", "2"]) == 0
  names = set(os.listdir(out))
  assert {"episode.json", "episode.gif", "episode.png", "step_00_observed.png"} <= names
  rec = json.loads((out / "episode.json").read_text())
  assert len(rec["frames"]) >= 1 and rec["scene"] == "scene.json#0"
  res_path = tmp_path / "sweep.json"
  assert sweep.main(["--run", run, "--c", "0.5,2", "--lam", "0,1", "--K", "4",
                     "--env", "office", "--scenarios", "1", "--max-steps", "1",
                     "--root-samples", "6", "--clearance", "1", "--final-move", "max",
                     "--depth-axis", "--out", str(res_path)]) == 0
  res = json.loads(res_path.read_text())
  assert (res["config"]["clearance"], res["config"]["final_move"]) == (1, "max")
  assert res["config"]["depth_axis"] is True
  assert [(r["c"], r["lam"]) for r in res["settings"]] == [(0.5, 0), (0.5, 1), (2, 0), (2, 1)]
  assert (tmp_path / "sweep_K4.png").exists()


def test_tidy_and_sweep_refuse_bad_input(tmp_path, capsys):
  from experiments import sweep, tidy
  run = tmp_path / "run"
  run.mkdir()
  bad = tmp_path / "bad.json"
  bad.write_text(json.dumps({"environment": "office", "objects": [
      {"category": "book", "x": 0.9, "y": 0.0, "yaw": 0}]}))  # off the table
  out = tmp_path / "tidy"
  assert tidy.main(["--run", str(run), "--scene", str(bad), "--out", str(out)]) == 2
  err = capsys.readouterr().err
  assert err.count("\n") == 1 and "object 0" in err and not out.exists()
  res = tmp_path / "s.json"
  assert sweep.main(["--run", str(run), "--c", "0.5,x", "--out", str(res)]) == 2
  assert "--c: 'x' is not a number" in capsys.readouterr().err
  assert sweep.main(["--run", str(run), "--K", "16,1", "--out", str(res)]) == 2
  assert "--K" in capsys.readouterr().err
  assert sweep.main(["--run", str(run), "--method", "random", "--out", str(res)]) == 2
  assert "does not search" in capsys.readouterr().err
  assert sweep.main(["--run", str(run), "--K", "16,64", "--root-samples", "8",
                     "--out", str(res)]) == 2
  assert "--root-samples" in capsys.readouterr().err
  assert sweep.main(["--run", str(run), "--stop-xi", "1.5", "--out", str(res)]) == 2
  assert "--stop-xi" in capsys.readouterr().err
  assert sweep.main(["--run", str(run), "--clearance", "-1", "--out", str(res)]) == 2
  assert "--clearance" in capsys.readouterr().err
  assert not res.exists()
