"""Networks as pure functions of their weights, so jitted planning takes the weights as
arguments (replicated on the mesh) instead of baking them into the program as constants.

A ``Weighted(apply, weights)`` is called like the closure it replaces,
``fn(*inputs) == apply(weights, *inputs)``; the planners' jitted pieces split it with
``weights_of`` and rebuild it inside the trace with ``bind``. Any other callable (a test's
toy scorer, the uniform prior) has no weights and passes through unchanged.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any


@dataclasses.dataclass(frozen=True, eq=False)
class Weighted:
  """``apply(weights, *inputs)`` with its ``weights`` (a pytree of arrays)."""

  apply: Callable[..., Any]
  weights: Any

  def __call__(self, *inputs):
    return self.apply(self.weights, *inputs)


def weights_of(fn: Callable) -> Any:
  """The weights of a ``Weighted`` fn; None (an empty pytree) for any other callable."""
  return fn.weights if isinstance(fn, Weighted) else None


def bind(fn: Callable, weights: Any) -> Callable:
  """``fn`` computing with ``weights`` (e.g. the tracers of a jitted function's argument)
  instead of its own; any other callable is returned as it is."""
  return Weighted(fn.apply, weights) if isinstance(fn, Weighted) else fn
