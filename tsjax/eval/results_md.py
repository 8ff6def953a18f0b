"""RESULTS.md from the results files: per experiment, rates with Wilson intervals, paired sign
tests and per-environment tables, every figure computed from ``results/<experiment>/*.json``.

Each experiment folder holds an ``experiment.toml`` that says what the files are::

  order = 1
  title = "..."
  description = ["a paragraph", ...]

  [[settings]]                 # one per setting
  name = "..."
  files = ["pattern", ...]
  method = "tsmcts"            # optional, and envs = [...]

  [[tables]]                   # one per table, with the keys of its kind
  kind = "closed_loop"

A pattern is a path under ``results/`` where ``{a..b}`` stands for each integer a, ..., b; a
setting may name files of another experiment's folder. The kinds of table:

* ``closed_loop``: ``settings`` (names), ``reference`` (a name, optional), ``common`` (default
  true: only the scenarios every setting has), ``per_env`` (default true), ``execution`` (the
  arms' move outcomes), ``paper`` (a row of the paper's figures: ``label``, ``own_success``,
  ``tidiness``, ``steps``).
* ``stop_thresholds``: ``setting``, ``thresholds``: judged tidy had each episode stopped once
  its planner score first reached a threshold, read off its trace.
* ``score_bands``: ``setting``, ``edges``: the share of traced states the judge passes, per
  band of the planner's score.
* ``place_check``: ``settings`` of ``experiments.place_check`` files.
* ``bench``: ``setting`` (one ``experiments.bench --json`` file), ``rows`` of ``key``,
  ``label``, ``fmt`` and ``target``.
* ``stages``: ``settings`` (each one main job's ``metrics.json``), ``groups`` (optional
  ``label`` and ``stages`` to sum): wall seconds per stage, and the first's ÷ each other's.
* ``run_metrics``: ``settings`` (each one main job's ``metrics.json``), ``rows`` of ``key``
  (dotted, e.g. ``scorer.val_mse``), ``label`` and ``fmt``: the figures side by side, and
  each other's relative to the first's.

Episodes pair across settings by ``(env, scene)``: a pair is a win for a setting when its
episode is judged tidy and the other setting's is not. No JAX.

The files are read by ``tsjax.eval.results_store``; each kind of table is drawn by its function
in ``tsjax.eval.results_tables``, named in ``TABLES`` here.
"""

from __future__ import annotations

import os
import textwrap
from typing import Callable

from tsjax.eval.errors import EvaluationError
from tsjax.eval.results_store import EXPERIMENT, Store, expand
from tsjax.eval.results_tables import (bench, closed_loop, place_check, run_metrics,
                                       score_bands, stages, stop_thresholds)

HEADER = """# Results

Made by `python -m experiments.report` from the files under `results/`: every figure on this
page is computed from them, and `tests/eval/test_results_md.py` rebuilds the page and compares
it byte for byte, so edit the files' `experiment.toml` and rerun the command rather than this
page. Each results JSON carries its provenance (commit, command, config); the files listed
under each section say which commit wrote them and how.

- **judged tidy**: the independent judge (the mean of two scorers trained on a disjoint half of
  the data, never used for planning) scores the final table ≥ ξ = 0.85.
- **own success**: the planner's own scorer scores it ≥ ξ = 0.85 (the paper's success rate);
  **own only**: episodes the own scorer passed and the judge did not.
- **tidiness**: the planner's own final score, averaged; **steps**: moves, averaged over the
  episodes that succeeded; **overlaps**, **off table**: episodes ended by a failure rule;
  **out of moves**: episodes that used up their moves (10) before the planner's score reached
  its stop threshold, and ended without own success.
- **95 % CI**: Wilson score interval of judged tidy. **pairs**: episodes of two settings on the
  same scenario where exactly one was judged tidy, as wins–losses of the row against the
  reference row; **p**: the two-sided exact sign test of those pairs.
"""

TABLES: dict[str, Callable[[Store, dict, dict], list[str]]] = {
    "closed_loop": closed_loop, "stop_thresholds": stop_thresholds,
    "score_bands": score_bands, "place_check": place_check, "bench": bench,
    "stages": stages, "run_metrics": run_metrics}


def _notes(rels: list[str], provs: list[dict]) -> str:
  """Each distinct provenance note, with the files it is about when not all of them."""
  out = []
  for note in dict.fromkeys(p["note"] for p in provs if p.get("note")):
    about = [os.path.basename(r) for r, p in zip(rels, provs) if p.get("note") == note]
    if len(about) == len(rels):
      out.append(f" ({note})")
    else:
      which = f"`{about[0]}`" if len(about) == 1 else f"`{about[0]}` … `{about[-1]}`"
      out.append(f" ({which}, {len(about)} of them: {note})")
  return "".join(out)


def files_list(store: Store, exp: dict) -> list[str]:
  """One line per file pattern the experiment reads: count, commits, a command, notes."""
  used = {n for t in exp.get("tables", [])
          for n in t.get("settings", []) + ([t["setting"]] if "setting" in t else [])}
  lines, seen = [], set()
  for s in exp.get("settings", []):
    if s["name"] not in used:
      continue
    for pattern in s["files"]:
      if pattern in seen:
        continue
      seen.add(pattern)
      rels = expand(pattern)
      provs = [store.load(rel).get("provenance") for rel in rels]
      if any(p is None for p in provs):
        lines.append(f"- `results/{pattern}`: **a file without provenance**")
        continue
      commits = list(dict.fromkeys(p["commit"][:7] if p["commit"] else "unknown"
                                   for p in provs))
      how = ", provenance recorded from git history" if any(
          p.get("recorded") == "from git history" for p in provs) else ""
      made = "made by" if len(provs) == 1 else f"{len(provs)} files, the first made by"
      lines.append(f"- `results/{pattern}` (commit {', '.join(f'`{c}`' for c in commits)}"
                   f"{how}): {made} `{provs[0]['command']}`{_notes(rels, provs)}")
  return lines


def section(store: Store, exp: dict) -> list[str]:
  """One experiment: heading, description, tables, files."""
  lines = [f"## {exp['title']}", ""]
  for para in exp.get("description", []):
    lines += [textwrap.fill(para, 100, break_long_words=False, break_on_hyphens=False), ""]
  settings = {s["name"]: s for s in exp.get("settings", [])}
  for table in exp.get("tables", []):
    if table["kind"] not in TABLES:
      raise EvaluationError(f"{exp['folder']}: unknown table kind {table['kind']!r}")
    if table.get("title"):
      lines += [f"**{table['title']}**", ""]
    lines += [*TABLES[table["kind"]](store, settings, table), ""]
  files = files_list(store, exp)
  if files:
    lines += ["Files:", "", *files, ""]
  return lines


def render(root: str) -> str:
  """RESULTS.md's text from the results folder ``root``: the same bytes on every run."""
  store = Store(root)
  exps = store.experiments()
  if not exps:
    raise EvaluationError(f"no results/<experiment>/{EXPERIMENT} under {root}")
  lines = [HEADER, "Sections:", ""] + [f"- {e['title']}" for e in exps] + [""]
  for exp in exps:
    lines += section(store, exp)
  return "\n".join(lines).rstrip("\n") + "\n"


def write_atomic(path: str, text: str) -> None:
  """Writes ``text`` to ``path.tmp`` (UTF-8, ``\\n`` line ends), then renames it onto ``path``."""
  tmp = path + ".tmp"
  with open(tmp, "w", encoding="utf-8", newline="\n") as f:
    f.write(text)
  os.replace(tmp, path)
