"""The package's import graph: no circles, and planning never reaches the renderers.

Read from the source (module-level imports, as ``ast`` sees them), so a circle shows even if
Python's import order happens to tolerate it today.
"""

import ast
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = os.path.join(ROOT, "tsjax")
PLANNING = ("tsjax.dynamics", "tsjax.validity", "tsjax.mcts")


def _modules() -> dict[str, str]:
  out = {}
  for folder, _, files in os.walk(PACKAGE):
    for f in files:
      if f.endswith(".py"):
        rel = os.path.relpath(os.path.join(folder, f), ROOT)[:-3].replace(os.sep, ".")
        out[rel.removesuffix(".__init__")] = os.path.join(folder, f)
  return out


def _graph() -> dict[str, set[str]]:
  """module -> the tsjax modules it imports at module level (a package import counts as its
  ``__init__``; ``from pkg import mod`` as ``pkg.mod`` when that is a module)."""
  mods = _modules()
  graph = {}
  for name, path in mods.items():
    deps = set()
    for node in ast.parse(open(path).read()).body:
      targets = []
      if isinstance(node, ast.Import):
        targets = [a.name for a in node.names]
      elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
        subs = [f"{node.module}.{a.name}" for a in node.names]
        # ``from pkg import mod``: the submodules; ``from mod import name``: the module
        targets = subs if all(t in mods for t in subs) else [node.module] + subs
      for t in targets:
        if t in mods and t != name:
          deps.add(t)
    graph[name] = deps
  return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
  state, stack = {}, []

  def visit(n):
    state[n] = 1
    stack.append(n)
    for m in sorted(graph[n]):
      if state.get(m) == 1:
        return stack[stack.index(m):] + [m]
      if m not in state:
        found = visit(m)
        if found:
          return found
    stack.pop()
    state[n] = 2
    return None

  for n in sorted(graph):
    if n not in state:
      found = visit(n)
      if found:
        return found
  return None


def _reachable(graph, start):
  seen, todo = set(), [start]
  while todo:
    n = todo.pop()
    for m in graph[n]:
      if m not in seen:
        seen.add(m)
        todo.append(m)
  return seen


def test_the_import_graph_has_no_circle():
  graph = _graph()
  assert _cycle(graph) is None, " -> ".join(_cycle(graph))


def test_planning_never_imports_the_renderers():
  graph = _graph()
  for start in [n for n in graph if n.startswith(PLANNING)]:
    bad = sorted(m for m in _reachable(graph, start) if m.startswith("tsjax.render"))
    assert not bad, (start, bad)


def test_names_and_configs_import_no_jax():
  code = ("import sys, tsjax.names, tsjax.config, tsjax.eval.options, tsjax.eval.report; "
          "sys.exit('jax' in sys.modules)")
  assert subprocess.run([sys.executable, "-c", code], cwd=ROOT).returncode == 0


def test_reading_photographs_never_imports_the_renderers():
  graph = _graph()
  bad = sorted(m for m in _reachable(graph, "tsjax.photo") if m.startswith("tsjax.render"))
  assert not bad, bad
  code = ("import sys, tsjax.photo; "
          "sys.exit(any(m in sys.modules for m in ('pybullet', 'mujoco', 'tsjax.render')))")
  assert subprocess.run([sys.executable, "-c", code], cwd=ROOT).returncode == 0
