"""Parsing and checking the evaluation's inputs, and the modules that do it without JAX."""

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


def test_parsing_and_the_command_lines_import_no_jax():
  code = ("import sys, tsjax.eval, tsjax.eval.errors, tsjax.eval.options, tsjax.eval.metrics, "
          "tsjax.eval.report, experiments.evaluate, experiments.sweep, experiments.tidy; "
          "experiments.evaluate.parser().parse_args(['--run', 'r', '--out', 'o.json']); "
          "sys.exit('jax' in sys.modules)")
  assert subprocess.run([sys.executable, "-c", code], cwd=ROOT).returncode == 0


def test_parse_list():
  assert options.parse_list("all", names.METHODS, "method") == names.METHODS
  assert options.parse_list("random, tsmcts", names.METHODS, "method") == (
      "random", "tsmcts")
  with pytest.raises(EvaluationError, match="unknown method 'mcts'"):
    options.parse_list("tsmcts,mcts", names.METHODS, "method")
