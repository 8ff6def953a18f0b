"""tsjax.provenance: the commit and dirty flag of a checkout, and the quoted command line."""

from __future__ import annotations

import shutil
import subprocess
import sys
import types

import pytest

from tsjax import provenance

needs_git = pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")


def _git(cwd, *args):
  return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=cwd,
                        capture_output=True, text=True, check=True).stdout.strip()


@needs_git
def test_git_commit_and_dirty_flag(tmp_path):
  _git(tmp_path, "init", "-q")
  (tmp_path / "a.txt").write_text("one\n")
  _git(tmp_path, "add", "a.txt")
  _git(tmp_path, "commit", "-q", "-m", "first")
  head = _git(tmp_path, "rev-parse", "HEAD")
  assert provenance.git_commit(str(tmp_path)) == (head, False)
  (tmp_path / "new.json").write_text("{}\n")  # untracked: still clean
  assert provenance.git_commit(str(tmp_path)) == (head, False)
  (tmp_path / "a.txt").write_text("two\n")  # a tracked file changed
  assert provenance.git_commit(str(tmp_path)) == (head, True)


@needs_git
def test_git_commit_outside_a_checkout_is_none(tmp_path):
  assert provenance.git_commit(str(tmp_path)) == (None, None)


def test_command_line_is_shell_quoted():
  cmd = provenance.command_line("experiments.evaluate",
                                ["--run", "runs/my run", "--lam", "0", "--out", "a'b.json"])
  assert cmd == ("python -m experiments.evaluate --run 'runs/my run' --lam 0 "
                 "--out 'a'\"'\"'b.json'")


def test_provenance_record(monkeypatch):
  monkeypatch.setattr(provenance, "git_commit", lambda path=None: ("f" * 40, True))
  config = {"K": 128, "envs": ["coffee"]}
  rec = provenance.provenance(config, ["--K", "128"], module="experiments.evaluate")
  assert rec == {"commit": "f" * 40, "dirty": True,
                 "command": "python -m experiments.evaluate --K 128",
                 "config": {"K": 128, "envs": ["coffee"]}}
  config["K"] = 64  # the record holds a copy
  assert rec["config"]["K"] == 128


def test_provenance_defaults_to_the_running_module_and_argv(monkeypatch):
  monkeypatch.setattr(provenance, "git_commit", lambda path=None: (None, None))
  main = types.ModuleType("__main__")
  main.__spec__ = types.SimpleNamespace(name="experiments.sweep")
  monkeypatch.setitem(sys.modules, "__main__", main)
  monkeypatch.setattr(sys, "argv", ["/x/sweep.py", "--c", "0.5,1"])
  rec = provenance.provenance({})
  assert rec == {"commit": None, "dirty": None,
                 "command": "python -m experiments.sweep --c 0.5,1", "config": {}}
  main.__spec__ = types.SimpleNamespace(name="experiments.__main__")
  assert provenance.main_module() == "experiments"
  main.__spec__ = None
  assert provenance.main_module() is None
  assert provenance.command_line(None, ["--x"]) == "python /x/sweep.py --x"
