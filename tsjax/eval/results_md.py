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

Episodes pair across settings by ``(env, scene)``: a pair is a win for a setting when its
episode is judged tidy and the other setting's is not. No JAX.
"""

from __future__ import annotations

import json
import os
import re
import textwrap
import tomllib
from typing import Any, Callable

from tsjax import names
from tsjax.eval.errors import EvaluationError
from tsjax.eval.metrics import execution_of, sign_test, wilson_ci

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

REASONS = {"collision": "collisions", "grasp_missed": "missed grasps",
           "no_grasp": "no grasp found", "dropped": "dropped", "ik_failed": "no IK solution",
           "toppled": "toppled"}
EXPERIMENT = "experiment.toml"  # per experiment folder: its title, description, settings, tables
_RANGE = re.compile(r"\{(\d+)\.\.(\d+)\}")


def expand(pattern: str) -> list[str]:
  """``"tuned/seed{15..17}.json"`` -> the three paths, in order (ranges may repeat)."""
  m = _RANGE.search(pattern)
  if not m:
    return [pattern]
  lo, hi = int(m.group(1)), int(m.group(2))
  if hi < lo:
    raise EvaluationError(f"bad range {m.group(0)} in {pattern!r}")
  return [p for i in range(lo, hi + 1)
          for p in expand(pattern[:m.start()] + str(i) + pattern[m.end():])]


class Store:
  """The results folder: its JSON files read once, its experiments in order."""

  def __init__(self, root: str):
    self.root = root
    self._files: dict[str, dict] = {}

  def load(self, rel: str) -> dict:
    """The JSON at ``rel`` under the root."""
    if rel not in self._files:
      path = os.path.join(self.root, rel)
      if not os.path.isfile(path):
        raise EvaluationError(f"no results file {path}")
      with open(path) as f:
        self._files[rel] = json.load(f)
    return self._files[rel]

  def experiments(self) -> list[dict]:
    """Every ``<folder>/experiment.toml``, with its ``folder``, by ``order`` then folder."""
    found = []
    for name in sorted(os.listdir(self.root)):
      path = os.path.join(self.root, name, EXPERIMENT)
      if os.path.isfile(path):
        with open(path, "rb") as f:
          try:
            found.append(dict(tomllib.load(f), folder=name))
          except tomllib.TOMLDecodeError as e:
            raise EvaluationError(f"{path}: not valid TOML ({e})") from None
    return sorted(found, key=lambda e: (e.get("order", 1000), e["folder"]))


def setting_files(setting: dict) -> list[str]:
  """A setting's file paths under the results folder, its patterns expanded in order."""
  return [p for pattern in setting.get("files", []) for p in expand(pattern)]


def episodes(store: Store, setting: dict) -> dict[tuple[str, str], dict]:
  """{(env, scene): episode} of one setting, each episode with its file's ξ and stop ξ."""
  method, envs = setting.get("method", "tsmcts"), setting.get("envs")
  out: dict[tuple[str, str], dict] = {}
  for rel in setting_files(setting):
    res = store.load(rel)
    cfg = res.get("config", {})
    xi = cfg.get("xi") or cfg.get("plan", {}).get("search", {}).get("xi") or names.XI
    stop = cfg.get("stop") or cfg.get("stop_xi") or xi  # the evaluation records either
    for e in res["episodes"]:
      if e["method"] != method or (envs and e["env"] not in envs):
        continue
      key = (e["env"], e["scene"])
      if key in out:
        raise EvaluationError(f"setting {setting['name']!r}: scene {key} twice ({rel})")
      out[key] = dict(e, xi=xi, stop_xi=stop)
  if not out:
    raise EvaluationError(f"setting {setting['name']!r}: no {method} episodes")
  return out


def pairs(a: dict, b: dict) -> tuple[int, int]:
  """(wins, losses) of ``a`` against ``b`` on their shared scenarios, by judge_success."""
  shared = [k for k in a if k in b]
  wins = sum(bool(a[k]["judge_success"]) and not b[k]["judge_success"] for k in shared)
  losses = sum(bool(b[k]["judge_success"]) and not a[k]["judge_success"] for k in shared)
  return wins, losses


def counts(eps: list[dict]) -> dict[str, Any]:
  """The pooled figures of a list of episodes."""
  won = [e for e in eps if e["success"]]
  failure = [e.get("failure", "") for e in eps]
  return {
      "n": len(eps), "judged": sum(bool(e["judge_success"]) for e in eps),
      "own": len(won), "own_only": sum(not e["judge_success"] for e in won),
      "tidiness": sum(e["final_score"] for e in eps) / len(eps),
      "steps": sum(e["steps"] for e in won) / len(won) if won else None,
      "collisions": sum(e["collisions"] for e in eps) / len(eps),
      "overlap": failure.count("overlap"), "off_workspace": failure.count("off_workspace"),
      "step_limit": failure.count("step_limit"),
  }


def pct(k: int, n: int) -> str:
  """``k/n`` as a percentage with one decimal (``–`` for n = 0)."""
  return f"{100.0 * k / n:.1f} %" if n else "–"


def ci(k: int, n: int) -> str:
  """The Wilson 95 % interval of ``k/n`` in percent."""
  lo, hi = wilson_ci(k, n)
  return f"{100 * lo:.1f}–{100 * hi:.1f} %"


def pair_text(w: int, l: int) -> tuple[str, str]:
  """(``"w–l"``, the sign test's p to two significant digits)."""
  return f"{w}–{l}", f"{sign_test(w, l):.2g}"


def md_table(header: list[str], rows: list[list[str]]) -> list[str]:
  """A Markdown table's lines."""
  lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
  return lines + ["| " + " | ".join(r) + " |" for r in rows]


def _select(store: Store, settings: dict[str, dict], table: dict) -> dict[str, dict]:
  """{name: episodes} of a table's settings, cut to their shared scenarios if ``common``."""
  chosen = {}
  for name in table["settings"]:
    if name not in settings:
      raise EvaluationError(f"table names an unknown setting {name!r}")
    chosen[name] = episodes(store, settings[name])
  if table.get("common", True):
    shared = set.intersection(*(set(e) for e in chosen.values()))
    chosen = {n: {k: e[k] for k in e if k in shared} for n, e in chosen.items()}
  return chosen


def closed_loop(store: Store, settings: dict[str, dict], table: dict) -> list[str]:
  """Pooled rates, pairs against the reference, per-environment counts, execution reasons."""
  chosen = _select(store, settings, table)
  ref = table.get("reference")
  header = ["setting", "episodes", "judged tidy", "95 % CI", "own success", "own only",
            "tidiness", "steps", "collisions/ep", "overlaps", "off table", "out of moves"]
  if ref:
    header += [f"pairs vs {ref}", "p"]
  rows = []
  for name, eps in chosen.items():
    c = counts(list(eps.values()))
    steps = "–" if c["steps"] is None else f"{c['steps']:.2f}"
    row = [name, str(c["n"]), f"{c['judged']}/{c['n']} ({pct(c['judged'], c['n'])})",
           ci(c["judged"], c["n"]), pct(c["own"], c["n"]), str(c["own_only"]),
           f"{c['tidiness']:.3f}", steps,
           f"{c['collisions']:.2f}", str(c["overlap"]), str(c["off_workspace"]),
           str(c["step_limit"])]
    if ref:
      row += ["–", "–"] if name == ref else list(pair_text(*pairs(eps, chosen[ref])))
    rows.append(row)
  paper = table.get("paper")
  if paper:
    row = [paper["label"], "–", "–", "–", pct(paper["own_success"], 1.0), "–",
           f"{paper['tidiness']:.3f}", f"{paper['steps']:.2f}"] + ["–"] * (len(header) - 8)
    rows.append(row)
  lines = md_table(header, rows)
  envs = [v for v in names.ENVIRONMENTS
          if any(k[0] == v for eps in chosen.values() for k in eps)]
  if table.get("per_env", True) and len(envs) > 1:
    lines += ["", *per_env(chosen, envs, ref)]
  if table.get("execution"):
    lines += ["", *execution(chosen)]
  return lines


def per_env(chosen: dict[str, dict], envs: list[str], ref: str | None) -> list[str]:
  """Judged tidy per environment, then each setting's pairs against the reference."""
  rows = []
  for name, eps in chosen.items():
    row = [name]
    for v in envs:
      vals = [e for k, e in eps.items() if k[0] == v]
      k = sum(bool(e["judge_success"]) for e in vals)
      row.append(f"{k}/{len(vals)} ({pct(k, len(vals))})" if vals else "–")
    rows.append(row)
  for name, eps in chosen.items():
    if ref and name != ref:
      row = [f"pairs, {name} vs {ref}"]
      for v in envs:
        w, l = pairs({k: e for k, e in eps.items() if k[0] == v}, chosen[ref])
        text, p = pair_text(w, l)
        row.append(f"{text} (p {p})")
      rows.append(row)
  return md_table(["judged tidy", *envs], rows)


def execution(chosen: dict[str, dict]) -> list[str]:
  """How the executor carried out each move (the traces' ``execution.reason``, counted by
  ``metrics.execution_of``)."""
  done = {name: execution_of(list(eps.values())) for name, eps in chosen.items()}
  seen = {r for x in done.values() for r in x["reasons"] if r != "ok"}
  cols = [r for r in REASONS if r in seen] + sorted(seen - set(REASONS))
  rows = []
  for name, x in done.items():
    rows.append([name, str(x["moves"]), f"{x['as_planned']} ({pct(x['as_planned'], x['moves'])})",
                 *(str(x["reasons"].get(r, 0)) for r in cols)])
  return md_table(["moves by the arm", "moves", "as planned",
                   *(REASONS.get(r, r) for r in cols)], rows)


def _stopped_judged(e: dict, threshold: float) -> bool:
  """Judged tidy had the episode stopped once its score first reached ``threshold``."""
  trace = e["trace"]
  first = next((i for i, t in enumerate(trace) if t["score"] >= threshold), None)
  if first is None or first == len(trace) - 1:
    return bool(e["judge_success"])
  return trace[first]["judge"] >= e["xi"]


def stop_thresholds(store: Store, settings: dict[str, dict], table: dict) -> list[str]:
  """Judged tidy per stop threshold, each at most the runs' own stop ξ."""
  eps = list(episodes(store, settings[table["setting"]]).values())
  rows = []
  for thr in table["thresholds"]:
    if any(thr > e["stop_xi"] for e in eps):
      raise EvaluationError(f"stop threshold {thr} above the runs' own stop ξ")
    k = sum(_stopped_judged(e, thr) for e in eps)
    rows.append([f"{thr:.2f}", f"{k}/{len(eps)} ({pct(k, len(eps))})", ci(k, len(eps))])
  return md_table([f"{table['setting']}: stop at", "judged tidy", "95 % CI"], rows)


def score_bands(store: Store, settings: dict[str, dict], table: dict) -> list[str]:
  """Every traced state by band of the planner's score: how many, how many judged tidy."""
  eps = list(episodes(store, settings[table["setting"]]).values())
  edges = table["edges"]
  rows = []
  for i, lo in enumerate(edges):
    hi = edges[i + 1] if i + 1 < len(edges) else None
    states = [(t, e["xi"]) for e in eps for t in e["trace"]
              if t["score"] >= lo and (hi is None or t["score"] < hi)]
    k = sum(t["judge"] >= xi for t, xi in states)
    band = f"{lo:.2f}–{hi:.2f}" if hi is not None else f"≥ {lo:.2f}"
    rows.append([band, str(len(states)), f"{k} ({pct(k, len(states))})",
                 ci(k, len(states)) if states else "–"])
  return md_table(["planner's score", "states", "judged tidy", "95 % CI"], rows)


def place_check(store: Store, settings: dict[str, dict], table: dict) -> list[str]:
  """Each study's moves without and with the place check (their files' summaries)."""
  rows = []
  for name in table["settings"]:
    for rel in setting_files(settings[name]):
      s = store.load(rel)["summary"]
      for cond, label in (("off", "without"), ("on", "with")):
        c = s[cond]
        rows.append([name, label, str(c["moves"]),
                     f"{c['success']} ({pct(c['success'], c['moves'])})", str(c["collisions"]),
                     f"{1000 * c['median_position_error']:.1f} mm",
                     str(s["changed"]) if cond == "on" else "–"])
  return md_table(["study", "place check", "moves", "as planned", "collisions",
                   "median place error", "grasp changed"], rows)


def bench(store: Store, settings: dict[str, dict], table: dict) -> list[str]:
  """The named keys of one bench JSON, formatted, beside their targets."""
  files = setting_files(settings[table["setting"]])
  if len(files) != 1:
    raise EvaluationError("a bench table reads exactly one file")
  res = store.load(files[0])
  rows = []
  for r in table["rows"]:
    if r["key"] not in res:
      raise EvaluationError(f"{files[0]} has no {r['key']!r}")
    v = res[r["key"]]
    rows.append([r["label"], f"`{r['key']}`", format(v, r.get("fmt", "")),
                 r.get("target", "–")])
  return md_table(["figure", "key", "measured", "target"], rows)


TABLES: dict[str, Callable[[Store, dict, dict], list[str]]] = {
    "closed_loop": closed_loop, "stop_thresholds": stop_thresholds,
    "score_bands": score_bands, "place_check": place_check, "bench": bench}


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
