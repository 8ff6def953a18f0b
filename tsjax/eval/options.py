"""The evaluation's inputs: defaults, lists of names and numbers as the command line gives
them, and the checks of the search options. Imports no JAX, so the command-line tools
parse and check their arguments before any array library loads.

Scale: the paper runs 150 scenarios per environment. ``DEFAULT_SCENARIOS`` = 4 per
environment (100 episodes for the five methods) is what this 2-core CPU evaluates in
about an hour with the tuned search (20 tsmcts episodes took ~3 min at K = 128, plus
~1-2 min of compilation per method).
"""

from __future__ import annotations

from collections.abc import Sequence

from tsjax import names
from tsjax.eval.errors import EvaluationError

DEFAULT_SCENARIOS = 4  # per environment on this 2-core CPU (see the module docstring)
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
    check_known(n, known, what)
  return chosen


def check_known(value: str, known: Sequence[str], what: str) -> None:
  """Raises EvaluationError("unknown {what} 'value' (known: ...)") unless ``value`` is known."""
  if value not in known:
    raise EvaluationError(f"unknown {what} {value!r} (known: {', '.join(known)})")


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


def check_plan(plan) -> None:
  """The search settings a closed loop can run (``tsjax.config.PlanConfig``): K >= 2, W
  dividing K, 1 <= C < K (or the search cannot compare its candidates), root samples 0 or
  more than C, clearance >= 0, a known final move; raises EvaluationError naming the flag."""
  s = plan.search
  if s.num_simulations < 2:
    raise EvaluationError(f"--K must be >= 2, got {s.num_simulations}")
  if s.leaves_per_step < 1 or s.num_simulations % s.leaves_per_step:
    raise EvaluationError(f"--W must be >= 1 and divide --K {s.num_simulations}, "
                          f"got {s.leaves_per_step}")
  if not 1 <= s.num_candidates < s.num_simulations:
    raise EvaluationError(f"--C must be in [1, K) = [1, {s.num_simulations}), got "
                          f"{s.num_candidates} (set --C below --K)")
  if s.root_samples and s.root_samples <= s.num_candidates:
    raise EvaluationError(f"--root-samples must be 0 or more than the {s.num_candidates} "
                          f"candidates per node, got {s.root_samples}")
  if s.clearance < 0:
    raise EvaluationError(f"--clearance must be >= 0, got {s.clearance}")
  if s.final_move not in names.FINAL_MOVES:
    raise EvaluationError(f"--final-move must be one of {', '.join(names.FINAL_MOVES)}, "
                          f"got {s.final_move!r}")
