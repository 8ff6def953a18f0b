"""Typed, frozen configs and their presets; no JAX.

A preset is a function that returns a new config: ``quick``, ``paper`` and ``tiny`` a
``TrainConfig`` (``train.py``), ``policy_quick``, ``policy_paper`` and ``policy_tiny`` the
tidying policy's ``IQLConfig`` (``policy.py``), ``search_tuned`` and ``search_paper`` the
planner's ``PlanConfig`` (``search.py``). Run-level knobs (seed, output folder) come from the
command line. Configs go to and from JSON with ``to_dict`` / ``from_dict``, and single
fields are set by a dotted key with ``override`` (``--set scorer.width=8``); both refuse
unknown keys and wrong types with a one-line ``ConfigError`` that names the key.
"""

from tsjax.config.base import DTYPES, RENDERERS, SCHEDULES, ConfigError
from tsjax.config.io import from_dict, override, parse_assignment, to_dict
from tsjax.config.policy import (TRUNK_STAGES, IQLConfig, PolicyError, policy_paper,
                                 policy_preset, policy_quick, policy_tiny)
from tsjax.config.search import (SEARCH_PRESETS, PlanConfig, SearchConfig, SearchConfigError,
                                 search_paper, search_preset, search_tuned,
                                 with_simulations)
from tsjax.config.train import (ENSEMBLE_STEPS, MAX_ENSEMBLE, PRESETS, DataConfig,
                                ScorerConfig, StreamConfig, TrainConfig, paper, preset, quick,
                                tiny, with_seed)

__all__ = [
    "DTYPES", "ENSEMBLE_STEPS", "MAX_ENSEMBLE", "PRESETS", "RENDERERS", "SCHEDULES",
    "SEARCH_PRESETS", "TRUNK_STAGES", "ConfigError", "DataConfig", "IQLConfig", "PlanConfig",
    "PolicyError", "ScorerConfig", "SearchConfig", "SearchConfigError", "StreamConfig",
    "TrainConfig", "from_dict", "override", "paper", "parse_assignment", "policy_paper",
    "policy_preset", "policy_quick", "policy_tiny", "preset", "quick", "search_paper",
    "search_preset", "search_tuned", "tiny", "to_dict", "with_seed", "with_simulations",
]
