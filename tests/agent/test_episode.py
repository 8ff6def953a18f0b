"""The episode record (``tsjax.agent.episode``) of hand-made episodes, without running a loop."""

import math

import pytest

from agent_toys import two_object_scene
from tsjax import agent, robot

XI = 0.85
NAN = float("nan")


def _report(**fields) -> robot.ExecutionReport:
  base = dict(success=True, position_error=0.012345, origin_error=0.0, yaw_error=3.21987,
              major_yaw_error=0.0, grasp_missed=False, dropped=False, collision=False,
              ik_failed=False, toppled=False, max_displacement=0.0, seconds=0.0, sim_steps=0)
  return robot.ExecutionReport(**{**base, **fields})


def _episode(failure="", judge_score=0.9) -> agent.Episode:
  """Two moves: the first executed (with a NaN place error), the second not plannable."""
  frames = [agent.Frame(None, 0.2, 0.1, (0, 1, 2, 3), None, 0.5),
            agent.Frame(None, 0.5, NAN, (1, 4, 5, 0), None, 0.91),
            agent.Frame(None, 0.9, judge_score, None, None, NAN)]
  return agent.Episode("s", "coffee", two_object_scene(), frames=frames, steps=2, done=True,
                       tidy=True, failure=failure, final_score=0.9, judge_score=judge_score,
                       reports=[_report(position_error=NAN, grasp_strategy="rim"), None])


def test_the_record_rounds_scores_and_writes_nan_as_none():
  rec = _episode(judge_score=NAN).record("tsmcts", XI)
  assert rec["success"] and not rec["judge_success"]  # NaN judge: not graded tidy
  assert rec["judge_score"] is None and rec["final_score"] == 0.9
  trace = rec["trace"]
  assert [t["score"] for t in trace] == [0.2, 0.5, 0.9]
  assert [t["judge"] for t in trace] == [0.1, None, None]
  assert [t["action"] for t in trace] == [[0, 1, 2, 3], [1, 4, 5, 0], None]
  assert trace[1]["predicted"] == 0.91 and trace[2]["predicted"] is None
  assert "execution" not in trace[0]  # the start was left by no move
  assert trace[1]["execution"] == {"reason": "ok", "grasp": "rim", "teleported": False,
                                   "position_error": None, "yaw_error": 3.2199}
  assert trace[2]["execution"] is None  # the move could not be planned
  assert [o["category"] for o in rec["final_objects"]] == ["mug", "book"]
  assert rec["final_objects"][0]["yaw"] == pytest.approx(30.0, abs=0.01)


@pytest.mark.parametrize("failure, graded", [("", True), ("step_limit", True),
                                             ("no_valid_action", True), ("overlap", False),
                                             ("off_workspace", False)])
def test_the_judge_grades_only_states_no_state_rule_broke(failure, graded):
  e = _episode(failure=failure)
  assert (failure in agent.STATE_OK) == graded
  assert e.judge_success(XI) == graded and e.success == (failure == "")
  assert not _episode(failure=failure, judge_score=XI - 1e-3).judge_success(XI)
  assert math.isclose(e.record("tsmcts", XI)["judge_score"], 0.9)
