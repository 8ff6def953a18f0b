"""Wilson intervals and the paired sign test against values worked out by hand, and the
summaries and episode records of the results JSON (DESIGN.md)."""

import pytest

from tsjax.eval import metrics
from tsjax.eval.errors import EvaluationError


def _episode(method="tsmcts", env="coffee", success=True, judge=True, score=0.9, steps=3,
             collisions=0, scene="s"):
  return {"method": method, "env": env, "scene": scene, "success": success,
          "judge_success": judge, "final_score": score, "judge_score": score - 0.1,
          "steps": steps, "collisions": collisions, "out_of_workspace": 0,
          "final_objects": [{"category": "cup", "x": 0.1, "y": -0.2, "yaw": 30.0}]}


def test_wilson_ci_hand_values():
  # k = 8, n = 10, z = 1.96: p = 0.8, z²/n = 0.38416, centre = (0.8 + 0.19208) / 1.38416
  # = 0.71682, half = 1.96·sqrt(0.016 + 0.0009604) / 1.38416 = 0.18441.
  lo, hi = metrics.wilson_ci(8, 10)
  assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
  lo, hi = metrics.wilson_ci(0, 10)  # upper bound z²/(n + z²) = 3.8416 / 13.8416
  assert lo == 0.0 and hi == pytest.approx(0.27753, abs=1e-4)
  assert metrics.wilson_ci(0, 0) == (0.0, 1.0)
  with pytest.raises(EvaluationError):
    metrics.wilson_ci(3, 2)


def test_sign_test_hand_values():
  # 12 wins, 3 losses: n = 15, P(X <= 3) = (1 + 15 + 105 + 455) / 2^15 = 576 / 32768.
  assert metrics.sign_test(12, 3) == pytest.approx(2 * 576 / 32768)
  assert metrics.sign_test(3, 12) == metrics.sign_test(12, 3)
  # 1-1: both tails cover everything.
  assert metrics.sign_test(1, 1) == 1.0
  assert metrics.sign_test(0, 0) == 1.0
  # 6-0: 2 / 64.
  assert metrics.sign_test(6, 0) == pytest.approx(2 / 64)
  with pytest.raises(EvaluationError):
    metrics.sign_test(-1, 2)


def test_summary_numbers_and_keys():
  eps = [_episode(success=True, judge=False, score=0.9, steps=2, collisions=1),
         _episode(success=False, judge=True, score=0.5, steps=10),
         _episode(success=True, judge=True, score=1.0, steps=4),
         _episode(env="dining", success=False, judge=False, score=0.2, steps=10)]
  res = metrics.results(eps)
  assert list(res) == ["summary", "execution", "episodes"]
  s = res["summary"]["tsmcts"]["coffee"]
  assert list(s) == list(metrics.SUMMARY_KEYS) == [
      "success_rate", "success_ci", "judge_success_rate", "tidiness", "length", "collisions"]
  assert s["success_rate"] == pytest.approx(2 / 3)
  assert s["judge_success_rate"] == pytest.approx(2 / 3)
  assert s["tidiness"] == pytest.approx(0.8)
  assert s["length"] == pytest.approx(3.0)  # over the successful episodes only
  assert s["collisions"] == pytest.approx(1 / 3)
  assert s["success_ci"] == pytest.approx(list(metrics.wilson_ci(2, 3)))
  assert res["summary"]["tsmcts"]["dining"]["length"] is None
  assert list(res["episodes"][0]) == [
      "method", "env", "scene", "success", "judge_success", "final_score", "judge_score",
      "steps", "collisions", "out_of_workspace", "final_objects"]
  assert list(res["episodes"][0]["final_objects"][0]) == ["category", "x", "y", "yaw"]
  with pytest.raises(EvaluationError, match="final_objects"):
    metrics.results([{k: v for k, v in _episode().items() if k != "final_objects"}])


def _move(reason="ok", error=0.004, yaw=2.0, teleported=False):
  return {"score": 0.5, "judge": 0.5, "action": [0, 1, 1, 0], "predicted": 0.6,
          "execution": {"reason": reason, "grasp": "centroid", "teleported": teleported,
                        "position_error": error, "yaw_error": yaw}}


def test_execution_summary_counts_moves_by_kind_and_the_place_error():
  """Five moves over two episodes: 3 as planned, a missed grasp (no place error), one the
  planner could not plan; the distributions over the 3 placed moves (4, 6, 20 mm)."""
  first = {"score": 0.1, "judge": 0.1, "action": [0, 0, 0, 0], "predicted": 0.2}
  a = {**_episode(), "trace": [first, _move(error=0.004, yaw=1.0),
                               _move("grasp_missed", None, None), _move(error=0.020, yaw=9.0)]}
  b = {**_episode(), "out_of_workspace": 1,
       "trace": [first, {**_move(), "execution": None}, _move(error=0.006, yaw=3.0)]}
  ex = metrics.results([a, b])["execution"]["tsmcts"]
  assert ex["moves"] == 5 and ex["as_planned"] == 3 and ex["as_planned_rate"] == 0.6
  assert ex["reasons"] == {"grasp_missed": 1, "ok": 3, "unplanned": 1}
  assert ex["episodes"] == 2 and ex["off_table"] == 1 and ex["collisions_per_episode"] == 0
  assert ex["place_error_mm"] == pytest.approx({"mean": 10.0, "p50": 6.0, "p90": 17.2,
                                                "max": 20.0})
  assert ex["rotation_error_deg"]["p50"] == pytest.approx(3.0)
  assert metrics.quantiles([]) is None


def test_execution_summary_without_moves():
  ex = metrics.results([_episode()])["execution"]["tsmcts"]
  assert ex["moves"] == 0 and ex["as_planned_rate"] is None and ex["place_error_mm"] is None
