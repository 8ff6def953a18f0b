"""``python -m experiments.report [--results DIR] [--out RESULTS.md] [--readme README.md]``:
RESULTS.md from the results files.

Reads every ``DIR/<experiment>/experiment.toml`` (default ``results``) and the results JSON it
names, and writes per experiment its description, tables of pooled rates with Wilson 95 %
intervals, paired sign tests, per-environment counts, and the files with their provenance
(``tsjax.eval.results_md``). With ``--readme`` it also rewrites the README's table of current
results between its markers (``tsjax.eval.headline``). The same files give the same bytes. Bad input (a missing file, an
unknown setting or table kind) is one line on stderr and exit status 2; nothing is written.
"""

from __future__ import annotations

import argparse
import json
import sys

from tsjax.eval import headline, results_md
from tsjax.eval.errors import EvaluationError


def parser() -> argparse.ArgumentParser:
  p = argparse.ArgumentParser(prog="python -m experiments.report",
                              description=__doc__.split("\n\n")[0])
  p.add_argument("--results", default="results",
                 help="the results folder, one sub-folder per experiment (default %(default)s)")
  p.add_argument("--out", default="RESULTS.md", help="the page to write (default %(default)s)")
  p.add_argument("--readme", default=None,
                 help="also rewrite this README's table of current results (between its "
                      "markers)")
  return p


def main(argv=None) -> int:
  args = parser().parse_args(argv)
  try:
    text = results_md.render(args.results)
    if args.readme:
      with open(args.readme, encoding="utf-8") as f:
        readme = headline.replace_block(f.read(), headline.table(args.results), args.readme)
  except (EvaluationError, OSError, json.JSONDecodeError) as e:
    print(f"report: {e}", file=sys.stderr)
    return 2
  except KeyError as e:
    print(f"report: an experiment.toml or results file lacks the key {e}", file=sys.stderr)
    return 2
  results_md.write_atomic(args.out, text)
  if args.readme:
    results_md.write_atomic(args.readme, readme)
    print(f"wrote the table of current results in {args.readme}")
  sections = text.count("\n## ")
  print(f"wrote {args.out}: {sections} experiments from {args.results}/")
  return 0


if __name__ == "__main__":
  sys.exit(main())
