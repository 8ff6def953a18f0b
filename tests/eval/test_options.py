"""Parsing the evaluation's inputs; tsjax.names imports no JAX."""

import os
import subprocess
import sys

import pytest

from tsjax import names
from tsjax.eval import options
from tsjax.eval.errors import EvaluationError

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_names_import_no_jax():
  code = "import sys, tsjax.names; sys.exit('jax' in sys.modules)"
  assert subprocess.run([sys.executable, "-c", code], cwd=ROOT).returncode == 0


def test_parse_list():
  assert options.parse_list("all", names.METHODS, "method") == names.METHODS
  assert options.parse_list("random, tsmcts", names.METHODS, "method") == (
      "random", "tsmcts")
  with pytest.raises(EvaluationError, match="unknown method 'mcts'"):
    options.parse_list("tsmcts,mcts", names.METHODS, "method")
