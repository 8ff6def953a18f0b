"""The closed loop's numbers: episode records, their summaries (paper §VI-B, Table II),
rates with their confidence intervals, and the paired comparison of two settings.

An episode record (one dict per episode, the ``"episodes"`` list of the results JSON)::

  {"method", "env", "scene", "success", "judge_success", "final_score", "judge_score",
   "steps", "collisions", "out_of_workspace",
   "final_objects": [{"category", "x", "y", "yaw"}]}

The summary aggregates per method and environment (DESIGN.md, "Results JSON")::

  {method: {env: {"success_rate", "success_ci", "judge_success_rate", "tidiness",
                  "length", "collisions"}}}

* ``success_rate``: fraction of episodes that end tidy by the planner's own scorer
  (Ψθ ≥ ξ = 0.85) with no object off the workspace and no collision or overlap, within
  the step limit (the paper's failure rules, §VI-B).
* ``success_ci``: Wilson 95 % interval of ``success_rate``, ``[lo, hi]``.
* ``judge_success_rate``: the same rules graded by the independent judge scorer, which
  the planner never queries.
* ``tidiness``: mean final score of the planner's scorer over all episodes.
* ``length``: mean number of steps over the successful episodes (``None`` if none).
* ``collisions``: mean number of collision / overlap events per episode.

How the executor carried the moves out, per method (``execution_summary``, the results
JSON's ``"execution"``)::

  {method: {"moves", "as_planned", "as_planned_rate", "reasons": {reason: count},
            "episodes", "collisions_per_episode", "off_table", "teleported",
            "place_error_mm": {"mean", "p50", "p90", "max"},
            "rotation_error_deg": {"mean", "p50", "p90", "max"}}}

* ``moves``: executed moves (the traces' ``execution`` entries; a move the low-level
  planner could not turn into a grasp counts as ``reasons["unplanned"]``); ``as_planned``:
  those whose report says "ok" (``tsjax.robot.REASONS``).
* ``collisions_per_episode``: execution reports with reason "collision", per episode;
  ``off_table``: objects off the workspace at the episodes' ends, summed.
* ``place_error_mm``, ``rotation_error_deg``: the distribution over placed moves of the
  distance from the perceived centre to its target and of the rotation's error.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

from tsjax.eval.errors import EvaluationError

EPISODE_KEYS = ("method", "env", "scene", "success", "judge_success", "final_score",
                "judge_score", "steps", "collisions", "out_of_workspace", "final_objects")
SUMMARY_KEYS = ("success_rate", "success_ci", "judge_success_rate", "tidiness", "length",
                "collisions")
OBJECT_KEYS = ("category", "x", "y", "yaw")
EPISODE_EXTRA_KEYS = ("failure", "trace")  # optional: what ended it, the per-step scores


def wilson_ci(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
  """Wilson score interval for a binomial proportion.

  With p̂ = k/n: centre (p̂ + z²/2n) / (1 + z²/n), half width
  z·sqrt(p̂(1-p̂)/n + z²/4n²) / (1 + z²/n). For n = 0 the interval is [0, 1].

  Args:
    successes: k, the number of successes (0 ≤ k ≤ n).
    n: the number of trials.
    z: the normal quantile (1.96 for 95 %).

  Returns:
    (lo, hi), clipped to [0, 1].
  """
  if n < 0 or not 0 <= successes <= max(n, 0):
    raise EvaluationError(f"wilson_ci: need 0 <= successes <= n, got {successes}/{n}")
  if n == 0:
    return 0.0, 1.0
  p = successes / n
  z2 = z * z
  denom = 1.0 + z2 / n
  centre = (p + z2 / (2 * n)) / denom
  half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / denom
  return max(0.0, centre - half), min(1.0, centre + half)


def sign_test(wins: int, losses: int) -> float:
  """Two-sided exact sign test of paired outcomes: the probability, under "neither setting
  is better" (each discordant pair a fair coin), of a split at least as uneven as
  ``wins``–``losses``. Ties (pairs with the same outcome) are left out by the caller.

  p = min(1, 2·Σ_{i ≤ min(w, l)} C(n, i) / 2ⁿ) with n = w + l; p = 1 for n = 0.
  """
  if wins < 0 or losses < 0:
    raise EvaluationError(f"sign_test: need counts >= 0, got {wins} and {losses}")
  n = wins + losses
  if n == 0:
    return 1.0
  k = min(wins, losses)
  tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0 ** n
  return min(1.0, 2.0 * tail)


def mean_or_none(values: Sequence[float]) -> float | None:
  """The mean of ``values``, or None when there are none."""
  return float(sum(values) / len(values)) if values else None


def summarize_group(episodes: Sequence[dict]) -> dict:
  """The six summary numbers of one (method, env) group of episode records."""
  n = len(episodes)
  wins = sum(bool(e["success"]) for e in episodes)
  lo, hi = wilson_ci(wins, n)
  return {
      "success_rate": wins / n if n else 0.0,
      "success_ci": [lo, hi],
      "judge_success_rate": (sum(bool(e["judge_success"]) for e in episodes) / n
                             if n else 0.0),
      "tidiness": mean_or_none([float(e["final_score"]) for e in episodes]),
      "length": mean_or_none([float(e["steps"]) for e in episodes if e["success"]]),
      "collisions": mean_or_none([float(e["collisions"]) for e in episodes]),
  }


def quantiles(values: Sequence[float]) -> dict | None:
  """{"mean", "p50", "p90", "max"} of ``values`` (None when there are none); percentiles
  by linear interpolation between the sorted values."""
  if not values:
    return None
  v = sorted(float(x) for x in values)

  def at(q: float) -> float:
    i = q * (len(v) - 1)
    lo = int(math.floor(i))
    hi = min(lo + 1, len(v) - 1)
    return v[lo] + (v[hi] - v[lo]) * (i - lo)

  return {"mean": sum(v) / len(v), "p50": at(0.5), "p90": at(0.9), "max": v[-1]}


def execution_of(episodes: Sequence[dict]) -> dict:
  """How the moves of ``episodes`` (records of one group, at least one) were carried out:
  one method's entry of ``execution_summary`` (the module docstring's ``"execution"``),
  from the records' traces."""
  reasons: dict[str, int] = {}
  place, turn = [], []
  teleported = 0
  for e in episodes:
    for step in e.get("trace", [])[1:]:
      if "execution" not in step:
        continue
      ex = step["execution"]
      if ex is None:
        reasons["unplanned"] = reasons.get("unplanned", 0) + 1
        continue
      reasons[ex["reason"]] = reasons.get(ex["reason"], 0) + 1
      teleported += bool(ex.get("teleported"))
      if ex.get("position_error") is not None:
        place.append(1000.0 * ex["position_error"])
      if ex.get("yaw_error") is not None:
        turn.append(ex["yaw_error"])
  moves = sum(reasons.values())
  ok = reasons.get("ok", 0)
  return {
      "moves": moves, "as_planned": ok, "as_planned_rate": ok / moves if moves else None,
      "reasons": dict(sorted(reasons.items())), "episodes": len(episodes),
      "collisions_per_episode": reasons.get("collision", 0) / len(episodes),
      "off_table": sum(int(e["out_of_workspace"]) for e in episodes),
      "teleported": teleported,
      "place_error_mm": quantiles(place), "rotation_error_deg": quantiles(turn)}


def execution_summary(episodes: Iterable[dict]) -> dict:
  """``{method: execution_of(its episodes)}``, methods in first-seen order."""
  groups: dict[str, list[dict]] = {}
  for e in episodes:
    groups.setdefault(e["method"], []).append(e)
  return {method: execution_of(eps) for method, eps in groups.items()}


def summarize(episodes: Iterable[dict]) -> dict:
  """``{method: {env: summary}}`` over episode records, in first-seen order."""
  groups: dict[str, dict[str, list[dict]]] = {}
  for e in episodes:
    groups.setdefault(e["method"], {}).setdefault(e["env"], []).append(e)
  return {m: {env: summarize_group(g) for env, g in by_env.items()}
          for m, by_env in groups.items()}


def results(episodes: Sequence[dict], **extra: Any) -> dict:
  """The results JSON object: ``{"summary", "execution", "episodes"}`` (+ ``extra``
  top-level keys, e.g. ``"config"`` or ``"notes"``)."""
  episodes = [check_episode(e) for e in episodes]
  return {"summary": summarize(episodes), "execution": execution_summary(episodes),
          "episodes": episodes, **extra}


def check_episode(e: dict) -> dict:
  """Returns ``e`` with the keys of DESIGN.md in order, then those of
  ``EPISODE_EXTRA_KEYS`` it has; raises on missing keys."""
  missing = [k for k in EPISODE_KEYS if k not in e]
  if missing:
    raise EvaluationError(f"episode record lacks {missing[0]!r}")
  out = {k: e[k] for k in EPISODE_KEYS}
  out["final_objects"] = [{k: o[k] for k in OBJECT_KEYS} for o in e["final_objects"]]
  out.update({k: e[k] for k in EPISODE_EXTRA_KEYS if k in e})
  return out
