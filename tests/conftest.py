"""Fixtures shared by test modules."""

import json
import os
import subprocess
import sys

import pytest

from tsjax import compile_cache

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="session", autouse=True)
def compile_cache_of_this_test_run(tmp_path_factory):
  """The commands' persistent compilation cache (``tsjax.compile_cache``) in a folder of
  this test run, never the user's, for commands run in-process and in subprocesses alike;
  this process uses it too, so a program that several tests compile alike (the same
  network or search at the same shapes) is compiled once per run."""
  path = str(tmp_path_factory.mktemp("jax_compile_cache"))
  with pytest.MonkeyPatch.context() as mp:
    mp.setenv(compile_cache.ENV, path)
    compile_cache.enable(path)
    yield


@pytest.fixture(scope="session")
def trained_tiny_run(tmp_path_factory):
  """A run folder trained by ``python -m experiments.train --preset tiny`` in a fresh
  folder, once per session: it makes the tiny dataset and trains the scorers and the IQL
  policy (about a minute of CPU time, most of it compiling the policy's training step)."""
  base = tmp_path_factory.mktemp("tiny")
  run = str(base / "run")
  path = os.pathsep.join([ROOT] + [p for p in [os.environ.get("PYTHONPATH")] if p])
  proc = subprocess.run([sys.executable, "-m", "experiments.train", "--preset", "tiny",
                         "--out", run, "--no-progress"], cwd=base, capture_output=True,
                        text=True, timeout=900, env={**os.environ, "PYTHONPATH": path})
  assert proc.returncode == 0, proc.stderr[-2000:]
  with open(os.path.join(run, "metrics.json")) as f:
    metrics = json.load(f)
  assert metrics["finished"] and "policy" in metrics["stages_done"], metrics["stages_done"]
  return run
