"""Rates with their confidence intervals, and the paired comparison of two settings."""

from __future__ import annotations

import math

from tsjax.eval.errors import EvaluationError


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
