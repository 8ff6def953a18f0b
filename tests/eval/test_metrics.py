"""The paired sign test against values worked out by hand."""

import pytest

from tsjax.eval import metrics
from tsjax.eval.errors import EvaluationError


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
