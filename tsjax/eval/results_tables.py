"""The kinds of table of RESULTS.md, each drawn from a section's settings and its
``[[tables]]`` entry (keys described in ``tsjax.eval.results_md``), and the figures they share:
pooled counts, paired wins and losses, percentages, Wilson intervals, Markdown tables. No JAX.
"""

from __future__ import annotations

from typing import Any

from tsjax import names
from tsjax.eval.errors import EvaluationError
from tsjax.eval.metrics import execution_of, sign_test, wilson_ci
from tsjax.eval.results_store import Store, episodes, setting_files

REASONS = {"collision": "collisions", "grasp_missed": "missed grasps",
           "no_grasp": "no grasp found", "dropped": "dropped", "ik_failed": "no IK solution",
           "toppled": "toppled"}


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


def _one_file_each(store: Store, settings: dict[str, dict], table: dict
                   ) -> list[tuple[str, dict]]:
  """(path, contents) of the one file of each of the table's ``settings``, in order."""
  runs = []
  for name in table["settings"]:
    files = setting_files(settings[name])
    if len(files) != 1:
      raise EvaluationError(f"a {table['kind']} table reads one file per setting ({name!r})")
    runs.append((files[0], store.load(files[0])))
  return runs


def stages(store: Store, settings: dict[str, dict], table: dict) -> list[str]:
  """Wall seconds per stage of main jobs (each setting one run's ``metrics.json``, its
  ``seconds``), and how many times longer the first setting took than each other. The
  table's optional ``groups`` (``[{label, stages}]``) sum stages that the jobs split
  differently; by default every stage is a row. The last row is the total."""
  names_ = table["settings"]
  runs = [res["seconds"] for _, res in _one_file_each(store, settings, table)]
  groups = table.get("groups") or [
      {"label": k, "stages": [k]}
      for k in dict.fromkeys(k for r in runs for k in r if k != "total")]
  rows = []
  for g in groups + [{"label": "total", "stages": ["total"]}]:
    vals = [sum(r[k] for k in g["stages"] if k in r) if any(k in r for k in g["stages"])
            else None for r in runs]
    row = [g["label"]] + ["–" if v is None else f"{v:,.0f}" for v in vals]
    row += [f"{vals[0] / v:.2f}×" if vals[0] and v else "–" for v in vals[1:]]
    rows.append(row)
  return md_table(["stage"] + [f"{n} (s)" for n in names_]
                  + [f"{names_[0]} ÷ {n}" for n in names_[1:]], rows)


def _dotted(res: dict, key: str, where: str):
  """``res``'s value at a dotted ``key`` ("scorer.val_mse"; a list's item by its index)."""
  v: Any = res
  for part in key.split("."):
    try:
      v = v[int(part)] if isinstance(v, list) else v[part]
    except (KeyError, IndexError, ValueError, TypeError):
      raise EvaluationError(f"{where} has no {key!r}") from None
  return v


def run_metrics(store: Store, settings: dict[str, dict], table: dict) -> list[str]:
  """Figures of main jobs side by side (each setting one run's ``metrics.json``; the
  table's ``rows``: ``key`` dotted into it, ``label``, ``fmt``), and each other setting's
  figure relative to the first's (+x %)."""
  names_ = table["settings"]
  runs = _one_file_each(store, settings, table)
  rows = []
  for r in table["rows"]:
    vals = [_dotted(res, r["key"], f) for f, res in runs]
    row = [r["label"], f"`{r['key']}`"] + [format(v, r.get("fmt", "")) for v in vals]
    row += [f"{100.0 * (v / vals[0] - 1.0):+.1f} %" if vals[0] else "–" for v in vals[1:]]
    rows.append(row)
  return md_table(["figure", "key"] + names_
                  + [f"{n} vs {names_[0]}" for n in names_[1:]], rows)
