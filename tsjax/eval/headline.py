"""The README's table of current results, made from the results files like RESULTS.md.

``table(root)`` gives judged tidy with its Wilson 95 % interval and own success for the tuned
search (``results/tuned``) and for every method of the Table II comparison
(``results/table2``); ``replace_block(text, table)`` puts it between the README's markers,
so ``python -m experiments.report --readme README.md`` keeps the README's figures those of
the files. No JAX.
"""

from __future__ import annotations

from tsjax.eval.errors import EvaluationError
from tsjax.eval.results_store import Store, episodes
from tsjax.eval.results_tables import ci, counts, md_table, pct

BEGIN = "<!-- results: made by python -m experiments.report --readme README.md -->"
END = "<!-- /results -->"
ROWS = (  # (experiment folder, setting name, label)
    ("tuned", "tuned (K 128)", "tsmcts, `--search tuned`"),
    ("table2", "tsmcts", "tsmcts, an earlier search setting"),
    ("table2", "tsmcts_binary", "tsmcts_binary (binary-label scorer)"),
    ("table2", "uniform_prior", "uniform_prior (no policy)"),
    ("table2", "greedy_policy", "greedy_policy (no search)"),
    ("table2", "random", "random"),
)


def table(root: str) -> str:
  """The Markdown table of ``ROWS`` from the results folder ``root``."""
  store = Store(root)
  settings = {(e["folder"], s["name"]): s for e in store.experiments()
              for s in e.get("settings", [])}
  rows = []
  for folder, name, label in ROWS:
    if (folder, name) not in settings:
      raise EvaluationError(f"{root}/{folder}: no setting {name!r} for the README's table")
    eps = list(episodes(store, settings[(folder, name)]).values())
    c = counts(eps)
    seeds = sorted({e["scene"].rsplit("-", 2)[-2] for e in eps}, key=int)
    rows.append([label, f"{c['n']} (seeds {seeds[0]}–{seeds[-1]})",
                 f"**{pct(c['judged'], c['n'])}**", ci(c["judged"], c["n"]),
                 pct(c["own"], c["n"])])
  return "\n".join(md_table(["method", "scenarios", "judged tidy", "95 % CI", "own success"],
                            rows)) + "\n"


def replace_block(text: str, block: str, where: str = "README.md") -> str:
  """``text`` with everything between the markers ``BEGIN`` and ``END`` replaced by
  ``block``."""
  if text.count(BEGIN) != 1 or text.count(END) != 1 or text.index(BEGIN) > text.index(END):
    raise EvaluationError(f"{where}: needs one {BEGIN!r} line and one {END!r} line after it")
  head, rest = text.split(BEGIN, 1)
  _, tail = rest.split(END, 1)
  return f"{head}{BEGIN}\n{block}{END}{tail}"
