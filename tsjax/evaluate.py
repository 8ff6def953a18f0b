"""A re-export of ``tsjax.eval`` for modules not yet moved: the names this module held, from
their homes in the ``tsjax.eval`` package."""

from __future__ import annotations

from tsjax.eval.closed_loop import (PlanStep, evaluate_run, file_episodes, input_errors,
                                    plan_once, run_method, sampled_episodes, short_evaluation,
                                    tidy_scene)
from tsjax.eval.errors import EvaluationError
from tsjax.eval.metrics import (EPISODE_EXTRA_KEYS, EPISODE_KEYS, OBJECT_KEYS, SUMMARY_KEYS,
                                check_episode, results, summarize, summarize_group, wilson_ci)
from tsjax.eval.networks import (CHECKPOINTS, ENSEMBLE_CHECKPOINT, Networks, ensemble_paths,
                                 untrained_run)
from tsjax.eval.options import (DEFAULT_BATCH, DEFAULT_SCENARIOS, DEFAULT_SIMULATIONS,
                                candidates_for, check_search_options, parse_floats, parse_ints,
                                parse_list)
from tsjax.eval.plots import (draw_actions, episode_figure, plot_sweep, plot_tree_summary,
                              save_episode)
from tsjax.eval.report import (markdown_path, markdown_table, sweep_heatmap_paths,
                               write_atomic, write_results)
from tsjax.eval.sweep import sweep_run

__all__ = [
    "CHECKPOINTS", "DEFAULT_BATCH", "DEFAULT_SCENARIOS", "DEFAULT_SIMULATIONS",
    "ENSEMBLE_CHECKPOINT", "EPISODE_EXTRA_KEYS", "EPISODE_KEYS", "EvaluationError", "Networks",
    "OBJECT_KEYS", "PlanStep", "SUMMARY_KEYS", "candidates_for", "check_episode",
    "check_search_options", "draw_actions", "ensemble_paths", "episode_figure", "evaluate_run",
    "file_episodes", "input_errors", "markdown_path", "markdown_table", "parse_floats",
    "parse_ints", "parse_list", "plan_once", "plot_sweep", "plot_tree_summary", "results",
    "run_method", "sampled_episodes", "save_episode", "short_evaluation", "summarize",
    "summarize_group", "sweep_heatmap_paths", "sweep_run", "tidy_scene", "untrained_run",
    "wilson_ci", "write_atomic", "write_results",
]
