"""``AgentConfig``: its checks, and its plan reaching the search."""

import dataclasses

import pytest

from tsjax import agent
from tsjax import config as config_lib

from agent_toys import with_search


def test_stop_threshold_below_xi_is_refused():
  with pytest.raises(config_lib.SearchConfigError, match="stop_xi"):
    config_lib.PlanConfig(stop_xi=0.5)


def test_leaves_per_step_must_divide_the_simulations_and_reach_the_search():
  with pytest.raises(agent.AgentError, match="leaves_per_step=3"):
    with_search(agent.AgentConfig(), num_simulations=64, leaves_per_step=3)
  sc = agent.search_config(with_search(agent.AgentConfig(), num_simulations=64,
                                       leaves_per_step=4))
  assert (sc.num_simulations, sc.leaves_per_step) == (64, 4)


def test_final_move_is_checked_and_reaches_the_search():
  with pytest.raises(agent.AgentError, match="final_move='best'"):
    with_search(agent.AgentConfig(), final_move="best")
  assert agent.search_config(with_search(agent.AgentConfig(), final_move="max")
                             ).final_move == "max"
  assert agent.search_config(agent.AgentConfig()).final_move == "visits"


def test_the_plan_is_nested_whole_and_its_grid_and_xi_are_the_agents():
  plan = config_lib.search_tuned()
  cfg = agent.AgentConfig(plan=plan)
  assert cfg.search is plan.search and agent.search_config(cfg) == plan.search
  assert cfg.grid == plan.search.grid and cfg.xi == plan.search.xi
  assert cfg.stop == 0.95
  assert dataclasses.replace(cfg, plan=config_lib.PlanConfig()).stop == cfg.xi
  # An override replaces one field and keeps the rest.
  assert agent.search_config(cfg, rollout_steps=0) == dataclasses.replace(plan.search,
                                                                          rollout_steps=0)
