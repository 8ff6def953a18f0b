"""notebooks/search_tree.ipynb runs top to bottom (nbclient) on a tiny run it makes itself."""

import os

import nbformat
import pytest
from nbclient import NotebookClient

from tsjax.eval import networks

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NOTEBOOK = os.path.join(ROOT, "notebooks", "search_tree.ipynb")


def _execute(tmp_path, monkeypatch, method: str, k: int):
  run = networks.untrained_run(str(tmp_path / "run"), "tiny")
  monkeypatch.setenv("TSJAX_RUN", run)
  monkeypatch.setenv("TSJAX_K", str(k))
  monkeypatch.setenv("TSJAX_ENV", "office")
  monkeypatch.setenv("TSJAX_METHOD", method)
  nb = nbformat.read(NOTEBOOK, as_version=4)
  NotebookClient(nb, timeout=900, kernel_name="python3",
                 resources={"metadata": {"path": ROOT}}).execute()
  outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
  assert not [o for o in outputs if o.output_type == "error"]
  text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
  assert f"office-0-0000 {method}" in text and "chosen move" in text
  assert "depth 0:   1 nodes" in text and "p = " in text
  images = [o for o in outputs if "image/png" in o.get("data", {})]
  assert len(images) >= 4  # observation, tree plots, branches, prior's actions


def test_notebook_executes_uniform_prior(tmp_path, monkeypatch):
  """The small default version: every cell, the search without the policy network."""
  _execute(tmp_path, monkeypatch, "uniform_prior", 4)


@pytest.mark.slow
def test_notebook_executes_tsmcts(tmp_path, monkeypatch):
  _execute(tmp_path, monkeypatch, "tsmcts", 16)
