"""notebooks/search_tree.ipynb runs top to bottom (nbclient) and shows a search tree: by
default tsmcts on the tiny run trained for the tests (``conftest.trained_tiny_run``: scorers
and IQL policy); the slow tests run it on networks it makes untrained itself, and on a
trained quick run (``runs/quick``) when one is present."""

from __future__ import annotations

import json
import os
import re

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NOTEBOOK = os.path.join(ROOT, "notebooks", "search_tree.ipynb")
QUICK_RUN = os.path.join(ROOT, "runs", "quick")
DEPTH = re.compile(r"depth (\d+):\s+(\d+) nodes,\s+(\d+) visits")


def _has_policy(run: str) -> bool:
  """Whether ``run`` is a finished run folder whose stages included the policy."""
  try:
    with open(os.path.join(run, "metrics.json")) as f:
      metrics = json.load(f)
  except (OSError, ValueError):
    return False
  return bool(metrics.get("finished")) and "policy" in metrics.get("stages_done", ())


def _execute(monkeypatch, settings: dict[str, str | None]) -> tuple[str, list]:
  """Run the notebook with the TSJAX_* variables ``settings`` (None: unset); returns the
  text it printed and its outputs, after checking that no cell failed."""
  for name, value in settings.items():
    if value is None:
      monkeypatch.delenv(name, raising=False)
    else:
      monkeypatch.setenv(name, value)
  nb = nbformat.read(NOTEBOOK, as_version=4)
  NotebookClient(nb, timeout=900, kernel_name="python3",
                 resources={"metadata": {"path": ROOT}}).execute()
  code = [c for c in nb.cells if c.cell_type == "code"]
  assert all(c.execution_count for c in code)  # every cell ran
  outputs = [o for c in code for o in c.outputs]
  assert not [o for o in outputs if o.output_type == "error"]
  text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
  return text, outputs


def _check_tree(text: str, outputs: list, scene: str, method: str, k: int) -> None:
  """The planning step, the tree per depth, the branches and the prior's moves are shown."""
  assert f"{scene} {method}" in text and "chosen move" in text
  depths = [tuple(map(int, m)) for m in DEPTH.findall(text)]
  assert [d for d, _, _ in depths] == list(range(len(depths))) and len(depths) >= 2, text
  assert depths[0][1:] == (1, k)  # the root, visited by every simulation ...
  assert depths[1][2] == k  # ... each of which went on through one of its children
  assert sum(n for _, n, _ in depths) <= k + 1
  assert re.search(r"principal variation: \[\(\d+, \d+, \d+, \d+\)", text), text
  assert len(re.findall(r"\): p = \d\.\d{4}", text)) == 5
  images = [o for o in outputs if "image/png" in o.get("data", {})]
  assert len(images) >= 4  # observation, tree plots, branches, prior's actions


def test_notebook_explores_a_trained_tiny_tsmcts(trained_tiny_run, monkeypatch):
  text, outputs = _execute(monkeypatch, {"TSJAX_RUN": trained_tiny_run, "TSJAX_K": "8",
                                         "TSJAX_ENV": "office", "TSJAX_METHOD": "tsmcts",
                                         "TSJAX_SEED": None})
  assert "no trained run found" not in text
  assert f"{trained_tiny_run} | image size (48, 64) | K 8 | notes: []" in text  # all nets
  _check_tree(text, outputs, "office-0-0000", "tsmcts", 8)


@pytest.mark.slow
def test_notebook_makes_untrained_networks_without_a_run(tmp_path, monkeypatch):
  text, outputs = _execute(monkeypatch, {"TSJAX_RUN": str(tmp_path / "none"), "TSJAX_K": "4",
                                         "TSJAX_ENV": "office",
                                         "TSJAX_METHOD": "uniform_prior", "TSJAX_SEED": None})
  assert "no trained run found: using untrained tiny networks" in text
  _check_tree(text, outputs, "office-0-0000", "uniform_prior", 4)


@pytest.mark.slow
@pytest.mark.skipif(not _has_policy(QUICK_RUN), reason="no trained quick run at runs/quick")
def test_notebook_explores_the_quick_run_by_default(monkeypatch):
  """With no settings the notebook plans on ``runs/quick`` (dining, tuned: K = 128,
  tsmcts)."""
  text, outputs = _execute(monkeypatch, {name: None for name in (
      "TSJAX_RUN", "TSJAX_SEARCH", "TSJAX_K", "TSJAX_ENV", "TSJAX_METHOD", "TSJAX_SEED")})
  assert "no trained run found" not in text and "runs/quick | image size" in text
  _check_tree(text, outputs, "dining-0-0000", "tsmcts", 128)
