"""The record of a closed-loop episode (paper Fig. 8): ``Frame`` per observed state,
``Episode`` while it runs and when it ends, and its entry of the results JSON
(``Episode.record``, DESIGN.md). ``tsjax.agent.loop`` fills them in.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from tsjax import geometry
from tsjax.world.scene import Scene

# Episode endings that leave the final state gradable by the judge (no state rule broken).
STATE_OK = ("", "step_limit", "no_valid_action")


class Frame(NamedTuple):
  """One step of an episode (paper Fig. 8): the observed state s_t and the prediction of
  s_{t+1} for the action chosen there."""

  observed: np.ndarray | None  # [H, W, 3] uint8 rendered s_t
  observed_score: float  # Ψθ(s_t), the planner's scorer
  judge_score: float  # Ψ_judge(s_t) (NaN without a judge)
  action: tuple[int, int, int, int] | None  # (object, row, col, bin) chosen at s_t
  predicted: np.ndarray | None  # [H, W, 3] uint8 composite of the planned s_{t+1}
  predicted_score: float  # Ψθ(composite), NaN when no action was taken


@dataclasses.dataclass
class Episode:
  """The record of one closed-loop episode (mutable while it runs)."""

  name: str
  env: str
  scene: Scene  # the current (finally: last) scene
  frames: list[Frame] = dataclasses.field(default_factory=list)
  steps: int = 0  # moves executed
  done: bool = False
  tidy: bool = False  # the planner's scorer reached ξ
  failure: str = ""  # "" | "off_workspace" | "overlap" | "step_limit" | "no_valid_action"
  collisions: int = 0  # overlap events + execution collisions
  out_of_workspace: int = 0  # objects off the workspace at the end
  reports: list = dataclasses.field(default_factory=list)  # robot.ExecutionReport
  final_score: float = float("nan")  # Ψθ of the last observation (the planner's scorer)
  judge_score: float = float("nan")  # Ψ_judge of the last observation
  pending: bool = True  # the current state has not been observed yet
  missed: dict = dataclasses.field(default_factory=dict)  # object -> [Grasp] that missed it
  # objects the arm cannot move from where they stand: a plan it could not start (out of
  # reach, ``ik_failed``, or no grasp) or a second missed grasp. Object -> its mask's
  # centroid (row, col) then; the search leaves it alone (``hands.without``) until it is
  # seen to have moved (``agent.loop.unstick``)
  stuck: dict = dataclasses.field(default_factory=dict)

  @property
  def success(self) -> bool:
    return self.tidy and not self.failure

  def judge_success(self, xi: float) -> bool:
    """The judge's grade of the final state: no failure of the state rules (off the
    workspace, overlap) and Ψ_judge ≥ ξ."""
    return self.failure in STATE_OK and self.judge_score >= xi

  def record(self, method: str, xi: float) -> dict:
    """The episode record of the results JSON (DESIGN.md), with two keys more: the
    ``failure`` that ended it ("" when none) and its ``trace``, one entry per observed
    state: the planner's and the judge's scores, the move chosen there, the planner's
    score of its predicted outcome and, for a state left by a move, how the executor
    carried that move out (``execution``: its ``ExecutionReport``'s reason, grasp
    strategy, whether it teleported, the place error in metres and the rotation error in
    degrees; None if the move could not be planned)."""
    return {
        "method": method, "env": self.env, "scene": self.name,
        "success": bool(self.success), "judge_success": bool(self.judge_success(xi)),
        "final_score": _finite(self.final_score), "judge_score": _finite(self.judge_score),
        "steps": int(self.steps), "collisions": int(self.collisions),
        "out_of_workspace": int(self.out_of_workspace),
        "final_objects": [{"category": o.instance.category, "x": round(float(o.x), 4),
                           "y": round(float(o.y), 4),
                           "yaw": round(float(geometry.object_yaw(o)), 2)}
                          for o in self.scene.objects],
        "failure": self.failure,
        "trace": [{"score": _round(f.observed_score), "judge": _round(f.judge_score),
                   "action": None if f.action is None else list(f.action),
                   "predicted": _round(f.predicted_score),
                   **({"execution": _execution(self.reports[i - 1])}
                      if 0 < i <= len(self.reports) else {})}
                  for i, f in enumerate(self.frames)],
    }


def _execution(report) -> dict | None:
  if report is None:
    return None
  return {"reason": report.reason, "grasp": report.grasp_strategy,
          "teleported": bool(report.teleported),
          "position_error": _round(report.position_error),
          "yaw_error": _round(report.yaw_error)}


def _round(v: float) -> float | None:
  v = _finite(v)
  return None if v is None else round(v, 4)


def _finite(v: float) -> float | None:
  return float(v) if np.isfinite(v) else None
