"""The evaluation's inputs: defaults, lists of names and numbers as the command line gives
them, and the checks of the search options. Imports no JAX, so the command-line tools
parse and check their arguments before any array library loads.

Scale: the paper runs 150 scenarios per environment. ``DEFAULT_SCENARIOS`` = 4 per
environment (100 episodes for the five methods) is what this 2-core CPU evaluates in
well under an hour at K = 32 (measured: ~1.7-2.6 s per episode step of batched TSMCTS
with the quick preset's networks at B = 16-8 on a loaded machine, plus ~1-2 min of
compilation per method).
"""

from __future__ import annotations

from collections.abc import Sequence

from tsjax import names
from tsjax.eval.errors import EvaluationError

DEFAULT_SCENARIOS = 4  # per environment on this 2-core CPU (see the module docstring)
DEFAULT_SIMULATIONS = 32
DEFAULT_BATCH = 8


def parse_list(text: str | None, known: Sequence[str], what: str,
               all_word: str = "all") -> tuple[str, ...]:
  """``"a,b"`` -> ``("a", "b")`` checked against ``known``; ``all``/None -> ``known``."""
  if text is None or text.strip() == all_word:
    return tuple(known)
  chosen = tuple(t.strip() for t in text.split(",") if t.strip())
  if not chosen:
    raise EvaluationError(f"empty {what} list")
  for n in chosen:
    if n not in known:
      raise EvaluationError(f"unknown {what} {n!r} (known: {', '.join(known)})")
  return chosen


def parse_names(value: str | Sequence[str] | None, known: Sequence[str],
                what: str) -> tuple[str, ...]:
  """``parse_list`` of a comma-separated string, "all", None or a sequence of names."""
  if isinstance(value, str) or value is None:
    return parse_list(value, known, what)
  value = tuple(value)
  return parse_list(",".join(value), known, what)


def parse_floats(text: str, what: str) -> tuple[float, ...]:
  """``"0.5,1,2"`` -> (0.5, 1.0, 2.0); a bad entry is an EvaluationError naming it."""
  out = []
  for t in str(text).split(","):
    t = t.strip()
    try:
      out.append(float(t))
    except ValueError:
      raise EvaluationError(f"--{what}: {t!r} is not a number") from None
  if not out:
    raise EvaluationError(f"--{what}: empty list")
  return tuple(out)


def parse_ints(text: str, what: str, minimum: int = 1) -> tuple[int, ...]:
  """``"16,64"`` -> (16, 64); an entry that is not an integer >= ``minimum`` is an
  EvaluationError naming the flag."""
  vals = parse_floats(text, what)
  if any(v != int(v) or v < minimum for v in vals):
    raise EvaluationError(f"--{what}: expected integers >= {minimum}, got {text!r}")
  return tuple(int(v) for v in vals)


def candidates_for(simulations: int) -> int:
  """C, the candidates per node of a K-simulation search: 8, or K // 2 for a small K (C < K
  or the search cannot compare its candidates)."""
  return min(8, simulations // 2)


def check_search_options(ks: Sequence[int], root_samples: int, stop_xi: float | None,
                         clearance: int = 0, final_move: str = "visits") -> None:
  """``--root-samples`` (0, or more than the candidates per node of every K),
  ``--stop-xi`` (in [ξ, 1]), ``--clearance`` (>= 0) and ``--final-move`` (one of
  ``names.FINAL_MOVES``); raises EvaluationError naming the flag."""
  if root_samples and any(root_samples <= candidates_for(k) for k in ks):
    c = max(candidates_for(k) for k in ks)
    raise EvaluationError(f"--root-samples must be 0 or more than the {c} candidates per "
                          f"node, got {root_samples}")
  if stop_xi is not None and not names.XI <= stop_xi <= 1.0:
    raise EvaluationError(f"--stop-xi must lie in [{names.XI}, 1], got {stop_xi}")
  if clearance < 0:
    raise EvaluationError(f"--clearance must be >= 0, got {clearance}")
  if final_move not in names.FINAL_MOVES:
    raise EvaluationError(f"--final-move must be one of {', '.join(names.FINAL_MOVES)}, "
                          f"got {final_move!r}")
