"""Evaluation: closed-loop episodes (paper §VI-B, Table II), sweeps, metrics and reports.

Modules, one concept each: ``errors`` (the bad-input error), ``options`` (defaults, parsed
lists, the checks of a search setting), ``metrics`` (records, summaries, intervals, a sign
test), ``report`` (tables and files), ``networks`` (a run's networks), ``closed_loop``
(episodes, ``evaluate_run``), ``open_loop`` (planning without executing: ``plan_once``,
``plan_moves``), ``sweep`` (``sweep_run``) and ``plots``.

The names of ``__all__`` load their module on first use, so that ``errors``, ``options``,
``metrics`` and ``report`` (and the command-line tools that check their arguments with
them) import no JAX.
"""

from __future__ import annotations

import importlib

_HOMES = {
    "EvaluationError": "errors",
    "DEFAULT_BATCH": "options", "DEFAULT_SCENARIOS": "options",
    "check_plan": "options", "parse_list": "options",
    "EPISODE_KEYS": "metrics", "SUMMARY_KEYS": "metrics", "results": "metrics",
    "sign_test": "metrics", "summarize": "metrics", "wilson_ci": "metrics",
    "markdown_table": "report", "write_atomic": "report", "write_results": "report",
    "Networks": "networks", "untrained_run": "networks",
    "evaluate_run": "closed_loop", "input_errors": "closed_loop", "run_method": "closed_loop",
    "short_evaluation": "closed_loop", "tidy_scene": "closed_loop",
    "PlanStep": "open_loop", "plan_once": "open_loop",
    "sweep_run": "sweep",
    "draw_actions": "plots", "plot_sweep": "plots", "plot_tree_summary": "plots",
    "save_episode": "plots",
}

__all__ = sorted(_HOMES)


def __getattr__(name: str):
  if name in _HOMES:
    return getattr(importlib.import_module(f"{__name__}.{_HOMES[name]}"), name)
  raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
  return sorted(set(globals()) | set(__all__))
