"""Results on disk: the Markdown table of a summary, the files written beside a results
JSON (its table, a sweep's heatmaps), and atomic writes. Imports no JAX."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence

from tsjax.eval.metrics import mean_or_none


def _fmt(v, spec: str) -> str:
  return "–" if v is None else format(v, spec)


def _pct(v) -> str:
  return "–" if v is None else f"{100 * v:.1f} %"


def markdown_table(summary: dict) -> str:
  """A Markdown table of a summary: one row per (method, environment), plus a per-method
  "average" row (mean of the environments' numbers) when a method has several."""
  header = ("| method | env | success | 95 % CI | judge success | tidiness | length "
            "| collisions |")
  lines = [header, "|" + "---|" * 8]
  for method, by_env in summary.items():
    rows = list(by_env.items())
    if len(rows) > 1:
      rows.append(("average", _average(list(by_env.values()))))
    for env, s in rows:
      lo, hi = s["success_ci"] if s["success_ci"] is not None else (None, None)
      ci = "–" if lo is None else f"{100 * lo:.1f}–{100 * hi:.1f} %"
      lines.append(f"| {method} | {env} | {_pct(s['success_rate'])} | {ci} "
                   f"| {_pct(s['judge_success_rate'])} | {_fmt(s['tidiness'], '.3f')} "
                   f"| {_fmt(s['length'], '.2f')} | {_fmt(s['collisions'], '.2f')} |")
  return "\n".join(lines) + "\n"


def _spread(q: dict | None) -> str:
  return "–" if q is None else f"{q['p50']:.1f} / {q['p90']:.1f}"


def execution_table(execution: dict) -> str:
  """A Markdown table of how each method's moves were carried out (``"execution"`` of the
  results JSON, ``tsjax.eval.metrics.execution_summary``): moves as planned, the failures by
  kind, collisions per episode, objects off the table and the place error's distribution."""
  lines = ["| method | moves | as planned | missed grasps | no grasp found | collisions "
           "| dropped | other | collisions / episode | off table | place error mm (p50 / p90) "
           "| rotation error ° (p50 / p90) |", "|" + "---|" * 12]
  named = ("ok", "grasp_missed", "no_grasp", "collision", "dropped")
  for method, x in execution.items():
    r = x["reasons"]
    other = sum(v for k, v in r.items() if k not in named)
    place, turn = x["place_error_mm"], x["rotation_error_deg"]
    lines.append(
        f"| {method} | {x['moves']} | {x['as_planned']} ({_pct(x['as_planned_rate'])}) "
        f"| {r.get('grasp_missed', 0)} | {r.get('no_grasp', 0)} | {r.get('collision', 0)} "
        f"| {r.get('dropped', 0)} | {other} | {x['collisions_per_episode']:.2f} "
        f"| {x['off_table']} | {_spread(place)} | {_spread(turn)} |")
  return "\n".join(lines) + "\n"


def _average(summaries: list[dict]) -> dict:
  def avg(key):
    vals = [s[key] for s in summaries if s[key] is not None]
    return mean_or_none(vals)
  return {"success_rate": avg("success_rate"), "success_ci": None,
          "judge_success_rate": avg("judge_success_rate"), "tidiness": avg("tidiness"),
          "length": avg("length"), "collisions": avg("collisions")}


def write_atomic(path: str | os.PathLike, text: str | bytes) -> None:
  """Writes ``path.tmp`` then renames it onto ``path``."""
  path = os.fspath(path)
  os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
  tmp = path + ".tmp"
  mode = "wb" if isinstance(text, bytes) else "w"
  with open(tmp, mode) as f:
    f.write(text)
  os.replace(tmp, path)


def _stem(json_path: str | os.PathLike) -> str:
  """``FILE.json`` -> ``FILE`` (other names are kept whole)."""
  root, ext = os.path.splitext(os.fspath(json_path))
  return root if ext == ".json" else os.fspath(json_path)


def markdown_path(json_path: str | os.PathLike) -> str:
  """``FILE.json`` -> ``FILE.md`` (other names get ``.md`` appended)."""
  return _stem(json_path) + ".md"


def sweep_heatmap_paths(json_path: str | os.PathLike, ks: Sequence[int]) -> dict[int, str]:
  """``{K: FILE_K<K>.png}``: a sweep's heatmap per K beside its ``FILE.json``."""
  root = _stem(json_path)
  return {k: f"{root}_K{k}.png" for k in ks}


def write_results(path: str | os.PathLike, res: dict) -> str:
  """Writes the results JSON and its Markdown table beside it (with an arm, the table of
  how the moves were carried out under it); returns the table."""
  table = markdown_table(res["summary"])
  if res.get("execution") and res.get("config", {}).get("executor", "teleport") != "teleport":
    table += "\n" + execution_table(res["execution"])
  write_atomic(path, json.dumps(res, indent=1, default=_json_default) + "\n")
  write_atomic(markdown_path(path), table)
  return table


def _json_default(o):
  try:
    import numpy as np  # pylint: disable=import-outside-toplevel
    if isinstance(o, np.generic):
      return o.item()
    if isinstance(o, np.ndarray):
      return o.tolist()
  except ImportError:  # pragma: no cover
    pass
  raise TypeError(f"not JSON serialisable: {type(o).__name__}")
