"""RESULTS.md: rebuilt from the committed results byte for byte, and its table maths on made-up
result files whose figures are worked out by hand."""

from __future__ import annotations

import glob
import json
import math
import os

import pytest

from experiments import report
from tsjax.eval import results_md, results_store, results_tables
from tsjax.eval.errors import EvaluationError

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_results_md_is_rebuilt_byte_for_byte():
  with open(os.path.join(ROOT, "RESULTS.md"), encoding="utf-8") as f:
    committed = f.read()
  assert results_md.render(os.path.join(ROOT, "results")) == committed, (
      "RESULTS.md differs from the results files: run python -m experiments.report")


def test_every_results_file_has_its_provenance():
  files = glob.glob(os.path.join(ROOT, "results", "**", "*.json"), recursive=True)
  assert files
  for path in files:
    with open(path) as f:
      prov = json.load(f).get("provenance")
    assert prov is not None, path
    assert {"commit", "command", "config"} <= set(prov), path
    assert prov["command"].startswith("python -m experiments."), path


def _episode(env, scene, judge, own, steps, failure="", trace=None):
  return {"method": "tsmcts", "env": env, "scene": scene, "success": own,
          "judge_success": judge, "final_score": 0.9 if own else 0.5, "judge_score": 0.0,
          "steps": steps, "collisions": 0, "out_of_workspace": 0, "final_objects": [],
          "failure": failure, "trace": trace or []}


def _results(episodes, stop_xi=0.95):
  return {"summary": {}, "episodes": episodes, "config": {"xi": 0.85, "stop_xi": stop_xi},
          "provenance": {"commit": "a" * 40, "command": "python -m experiments.evaluate --x",
                         "config": {}}}


def _write(root, rel, obj):
  """``obj`` as JSON, or a string as it is (an ``experiment.toml``)."""
  path = os.path.join(root, rel)
  os.makedirs(os.path.dirname(path), exist_ok=True)
  with open(path, "w") as f:
    f.write(obj) if isinstance(obj, str) else json.dump(obj, f)


MADE_UP = """order = 1
title = "Made up"
description = ["One paragraph."]

[[settings]]
name = "old"
files = ["exp/old_seed{1..2}.json"]

[[settings]]
name = "new"
files = ["exp/new.json"]

[[tables]]
kind = "closed_loop"
settings = ["old", "new"]
reference = "old"
"""


@pytest.fixture
def made_up(tmp_path):
  """Setting "new" against "old" on four coffee and two dining scenes (one only "old" has)."""
  root = str(tmp_path / "results")
  old = [_episode("coffee", "c0", True, True, 4), _episode("coffee", "c1", True, True, 6),
         _episode("coffee", "c2", False, False, 10, "step_limit"),
         _episode("coffee", "c3", False, True, 8), _episode("dining", "d0", True, True, 2),
         _episode("dining", "d9", True, True, 3)]
  new = [_episode("coffee", "c0", True, True, 5), _episode("coffee", "c1", False, False, 3,
                                                           "overlap"),
         _episode("coffee", "c2", True, True, 7), _episode("coffee", "c3", True, True, 9),
         _episode("dining", "d0", True, True, 1)]
  _write(root, "exp/old_seed1.json", _results(old[:3]))
  _write(root, "exp/old_seed2.json", _results(old[3:]))
  _write(root, "exp/new.json", _results(new))
  _write(root, "exp/experiment.toml", MADE_UP)
  return root


def _wilson(k, n, z=1.959963984540054):
  p = k / n
  centre = (p + z * z / (2 * n)) / (1 + z * z / n)
  half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
  return f"{100 * (centre - half):.1f}–{100 * (centre + half):.1f} %"


def test_closed_loop_table_by_hand(made_up):
  text = results_md.render(made_up)
  # The shared scenes are c0-c3 and d0 (d9 is old's alone). old: judged c0, c1, d0 = 3/5,
  # own c0, c1, c3, d0 = 4/5, steps over those (4 + 6 + 8 + 2) / 4 = 5.00, tidiness
  # (4 * 0.9 + 0.5) / 5 = 0.820, one out of moves. new: judged c0, c2, c3, d0 = 4/5, own 4/5,
  # steps (5 + 7 + 9 + 1) / 4 = 5.50, one overlap. Pairs: new wins c2, c3, loses c1: 2-1,
  # p = 2 * (1 + 3) / 8 = 1 -> "1".
  assert (f"| old | 5 | 3/5 (60.0 %) | {_wilson(3, 5)} | 80.0 % | 1 | 0.820 | 5.00 | 0.00 | 0 "
          "| 0 | 1 | – | – |") in text  # own only: c3
  assert (f"| new | 5 | 4/5 (80.0 %) | {_wilson(4, 5)} | 80.0 % | 0 | 0.820 | 5.50 | 0.00 | 1 "
          "| 0 | 0 | 2–1 | 1 |") in text
  # Per environment: coffee old 2/4, new 3/4; dining 1/1 each; pairs in coffee 2-1, dining 0-0.
  assert "| old | 2/4 (50.0 %) | 1/1 (100.0 %) |" in text
  assert "| new | 3/4 (75.0 %) | 1/1 (100.0 %) |" in text
  assert "| pairs, new vs old | 2–1 (p 1) | 0–0 (p 1) |" in text
  assert "`results/exp/old_seed{1..2}.json` (commit `aaaaaaa`): 2 files" in text
  assert results_md.render(made_up) == text  # the same bytes again


def test_without_common_scenes_each_setting_keeps_all_its_episodes(made_up):
  _write(made_up, "exp/experiment.toml", MADE_UP + "common = false\n")
  text = results_md.render(made_up)
  assert "| old | 6 | 4/6 (66.7 %) |" in text  # d9 counts for the rates, not for the pairs
  assert "| 2–1 | 1 |" in text


def test_sign_test_in_a_table_is_the_exact_tail():
  # 5 wins, 0 losses: p = 2 / 32.
  assert results_tables.pair_text(5, 0) == ("5–0", "0.062")


def test_stop_thresholds_and_score_bands_by_hand(tmp_path):
  root = str(tmp_path / "results")
  t1 = [{"score": 0.5, "judge": 0.4}, {"score": 0.87, "judge": 0.80},
        {"score": 0.96, "judge": 0.90}]
  t2 = [{"score": 0.6, "judge": 0.5}, {"score": 0.91, "judge": 0.86},
        {"score": 0.93, "judge": 0.84}]
  eps = [_episode("coffee", "a", True, True, 2, trace=t1),
         _episode("coffee", "b", False, False, 10, "step_limit", trace=t2)]
  _write(root, "s/r.json", _results(eps))
  _write(root, "s/experiment.toml", """title = "Stops"

[[settings]]
name = "x"
files = ["s/r.json"]

[[tables]]
kind = "stop_thresholds"
setting = "x"
thresholds = [0.85, 0.9, 0.95]

[[tables]]
kind = "score_bands"
setting = "x"
edges = [0.85, 0.9, 0.95]
""")
  text = results_md.render(root)
  # Stop at 0.85: a stops at 0.87 (judge 0.80, fails), b at 0.91 (0.86, passes): 1/2.
  # At 0.90: a at its last state (judged tidy), b at 0.91: 2/2. At 0.95: a's end, b never
  # reaches it and ends as it did (not judged tidy): 1/2.
  assert "| 0.85 | 1/2 (50.0 %) |" in text
  assert "| 0.90 | 2/2 (100.0 %) |" in text
  assert "| 0.95 | 1/2 (50.0 %) |" in text
  # Bands: [0.85, 0.90) holds 0.87 (fails); [0.90, 0.95) holds 0.91 (passes) and 0.93 (fails);
  # >= 0.95 holds 0.96 (passes).
  assert "| 0.85–0.90 | 1 | 0 (0.0 %) |" in text
  assert "| 0.90–0.95 | 2 | 1 (50.0 %) |" in text
  assert "| ≥ 0.95 | 1 | 1 (100.0 %) |" in text
  with pytest.raises(EvaluationError, match="stop"):
    _write(root, "s/r.json", _results(eps, stop_xi=0.9))
    results_md.render(root)


def test_stages_table_by_hand(tmp_path):
  root = str(tmp_path / "results")
  prov = {"commit": "a" * 40, "command": "python -m experiments.train", "config": {}}
  _write(root, "j/old.json", {"seconds": {"data": 60.0, "scorer": 900.0, "scorer_e1": 300.0,
                                           "total": 1260.0}, "provenance": prov})
  _write(root, "j/new.json", {"seconds": {"data": 30.0, "scorer": 500.0, "total": 530.0},
                              "provenance": prov})
  _write(root, "j/experiment.toml", """title = "Jobs"

[[settings]]
name = "old"
files = ["j/old.json"]

[[settings]]
name = "new"
files = ["j/new.json"]

[[tables]]
kind = "stages"
settings = ["old", "new"]

[[tables]]
kind = "stages"
settings = ["old", "new"]
groups = [{label = "scorers", stages = ["scorer", "scorer_e1"]}]
""")
  text = results_md.render(root)
  # Every stage: data 60 vs 30 (2.00×), scorer 900 vs 500 (1.80×), scorer_e1 only in old.
  assert "| data | 60 | 30 | 2.00× |" in text
  assert "| scorer | 900 | 500 | 1.80× |" in text
  assert "| scorer_e1 | 300 | – | – |" in text
  # Grouped: scorers 1,200 vs 500 (2.40×); the total 1,260 vs 530 (2.38×) closes each table.
  assert "| scorers | 1,200 | 500 | 2.40× |" in text
  assert text.count("| total | 1,260 | 530 | 2.38× |") == 2


def test_run_metrics_table_by_hand(tmp_path):
  root = str(tmp_path / "results")
  prov = {"commit": "a" * 40, "command": "python -m experiments.train", "config": {}}
  _write(root, "m/f32.json", {"scorer": {"val_mse": 0.040, "by_t": [0.1, 0.9]},
                              "provenance": prov})
  _write(root, "m/bf16.json", {"scorer": {"val_mse": 0.042, "by_t": [0.2, 0.9]},
                               "provenance": prov})
  _write(root, "m/experiment.toml", """title = "Dtypes"

[[settings]]
name = "f32"
files = ["m/f32.json"]

[[settings]]
name = "bf16"
files = ["m/bf16.json"]

[[tables]]
kind = "run_metrics"
settings = ["f32", "bf16"]
rows = [{key = "scorer.val_mse", label = "val MSE", fmt = ".3f"},
        {key = "scorer.by_t.0", label = "mean at t = 1", fmt = ".2f"}]
""")
  text = results_md.render(root)
  # 0.042 / 0.040 = 1.05: +5.0 %; 0.2 / 0.1: +100.0 %.
  assert "| val MSE | `scorer.val_mse` | 0.040 | 0.042 | +5.0 % |" in text
  assert "| mean at t = 1 | `scorer.by_t.0` | 0.10 | 0.20 | +100.0 % |" in text
  _write(root, "m/experiment.toml", """title = "Dtypes"

[[settings]]
name = "f32"
files = ["m/f32.json"]

[[tables]]
kind = "run_metrics"
settings = ["f32"]
rows = [{key = "judge.val_mse", label = "judge"}]
""")
  with pytest.raises(EvaluationError, match="judge.val_mse"):
    results_md.render(root)


def test_expand_ranges():
  assert results_store.expand("a/s{1..3}.json") == ["a/s1.json", "a/s2.json", "a/s3.json"]
  assert results_store.expand("x{0..1}_{5..6}") == ["x0_5", "x0_6", "x1_5", "x1_6"]
  assert results_store.expand("plain.json") == ["plain.json"]
  with pytest.raises(EvaluationError):
    results_store.expand("s{3..1}")


def test_report_command(made_up, tmp_path, capsys):
  out = str(tmp_path / "R.md")
  assert report.main(["--results", made_up, "--out", out]) == 0
  with open(out, encoding="utf-8") as f:
    assert f.read() == results_md.render(made_up)
  os.remove(os.path.join(made_up, "exp", "new.json"))
  assert report.main(["--results", made_up, "--out", out]) == 2
  assert "no results file" in capsys.readouterr().err
