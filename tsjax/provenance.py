"""Where a results file came from: the code's commit, the command line and the resolved config.

Every results JSON under ``results/`` carries ``"provenance": provenance(config)`` (DESIGN.md,
Provenance), so RESULTS.md can say which code and which command made each number. No JAX.
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from typing import Any, Sequence

_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__))


def _git(args: Sequence[str], cwd: str) -> str:
  return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True,
                        timeout=30).stdout


def git_commit(path: str | None = None) -> tuple[str | None, bool | None]:
  """The commit checked out where ``path`` lies, and whether tracked files differ from it.

  Args:
    path: a folder inside the checkout (default: this package's, so the commit is the code's
      whatever the working directory).

  Returns:
    (40-hex commit of ``HEAD``, dirty), or (None, None) without git or outside a checkout.
    Untracked files do not make it dirty (results being written are untracked).
  """
  cwd = path or _PACKAGE_DIR
  try:
    commit = _git(["rev-parse", "HEAD"], cwd).strip()
    status = _git(["status", "--porcelain", "--untracked-files=no"], cwd)
  except (OSError, subprocess.SubprocessError):
    return None, None
  return commit, bool(status.strip())


def main_module() -> str | None:
  """The module run as ``python -m NAME`` (``None`` for a script or an interactive session)."""
  spec = getattr(sys.modules.get("__main__"), "__spec__", None)
  name = getattr(spec, "name", None)
  if not name:
    return None
  return name[: -len(".__main__")] if name.endswith(".__main__") else name


def command_line(module: str | None, argv: Sequence[str]) -> str:
  """``python -m MODULE ARGV...``, shell-quoted (``python SCRIPT ARGV...`` without a module)."""
  head = ["python", "-m", module] if module else ["python", sys.argv[0] or "-"]
  return shlex.join([*head, *(str(a) for a in argv)])


def provenance(config: dict, argv: list[str] | None = None, *,
               module: str | None = None) -> dict[str, Any]:
  """The provenance record of a results file written now.

  Args:
    config: the resolved config the results were made with (copied, not referenced).
    argv: the command's arguments (default: ``sys.argv[1:]``).
    module: the entry point's module (default: the one run as ``python -m``).

  Returns:
    ``{"commit": str | None, "dirty": bool | None, "command": str, "config": dict}``.
  """
  argv = sys.argv[1:] if argv is None else list(argv)
  commit, dirty = git_commit()
  return {"commit": commit, "dirty": dirty,
          "command": command_line(module or main_module(), argv), "config": dict(config)}
