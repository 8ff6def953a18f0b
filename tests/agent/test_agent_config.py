"""``AgentConfig``: its checks, and its fields reaching the search's config."""

import pytest

from tsjax import agent


def test_stop_threshold_below_xi_is_refused():
  with pytest.raises(agent.AgentError, match="stop_xi"):
    agent.AgentConfig(stop_xi=0.5)


def test_leaves_per_step_must_divide_the_simulations_and_reach_the_search():
  with pytest.raises(agent.AgentError, match="leaves_per_step=3"):
    agent.AgentConfig(simulations=64, leaves_per_step=3)
  sc = agent.search_config(agent.AgentConfig(simulations=64, leaves_per_step=4))
  assert (sc.num_simulations, sc.leaves_per_step) == (64, 4)


def test_final_move_is_checked_and_reaches_the_search():
  with pytest.raises(agent.AgentError, match="final_move='best'"):
    agent.AgentConfig(final_move="best")
  assert agent.search_config(agent.AgentConfig(final_move="max")).final_move == "max"
  assert agent.search_config(agent.AgentConfig()).final_move == "visits"
