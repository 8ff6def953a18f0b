"""The README's table of current results: made from the results files, never typed."""

import os

import pytest

from tsjax.eval import headline
from tsjax.eval.errors import EvaluationError

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_the_readme_table_is_the_results_files():
  with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as f:
    readme = f.read()
  table = headline.table(os.path.join(ROOT, "results"))
  assert headline.replace_block(readme, table) == readme, (
      "README.md's results table differs from results/: run "
      "python -m experiments.report --readme README.md")
  # 452 of the tuned search's 480 scenarios were judged tidy (results/tuned).
  assert "| tsmcts, `--search tuned` | 480 (seeds 15–38) | **94.2 %** |" in table


def test_replace_block_needs_both_markers_in_order():
  text = f"a\n{headline.BEGIN}\nold\n{headline.END}\nb\n"
  assert headline.replace_block(text, "new\n") == f"a\n{headline.BEGIN}\nnew\n{headline.END}\nb\n"
  for bad in ("no markers", f"{headline.END}\n{headline.BEGIN}\n", f"{headline.BEGIN}\n"):
    with pytest.raises(EvaluationError, match="needs one"):
      headline.replace_block(bad, "x\n")
