"""The parts of ``python -m experiments.bench``: each module's ``run(quick) -> dict``."""

from __future__ import annotations

import argparse
import json
from typing import Callable


def cli(run: Callable[..., dict], module: str, argv=None, quick_help: str | None = None,
        description: str | None = None, indent: int | None = None) -> int:
  """``python -m experiments.benchmarks.<module> [--quick]``: print ``run``'s dict as JSON."""
  parser = argparse.ArgumentParser(prog=f"python -m experiments.benchmarks.{module}",
                                   description=description)
  parser.add_argument("--quick", action="store_true", help=quick_help)
  args = parser.parse_args(argv)
  print(json.dumps(run(quick=args.quick), sort_keys=True, indent=indent))
  return 0
