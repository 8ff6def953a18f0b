"""The tidying agent: observe -> plan -> execute -> re-observe (paper §V, §VI-B, Fig. 8).

  ``config``    ``AgentConfig``, the closed loop's knobs.
  ``rules``     the failure rules of §VI-B: an object off the workspace, objects overlapping.
  ``planners``  one planner maker per evaluated method, and their jitted pieces, sharded
                over a mesh (``on_mesh``).
  ``weighted``  networks as pure functions of their weights (``Weighted``), so jitted
                planning takes the weights as arguments.
  ``episode``   ``Episode`` and ``Frame``, an episode's record and its results-JSON entry.
  ``loop``      observation, ``run_pool`` / ``run_episodes`` and the execute step.

The tree-inspection names re-exported here (``tree_summary``, ``best_branch``,
``top_branches``, ``branch_images``, ``prior_top_actions``, ``BranchNode``) live in
``tsjax.mcts.inspect``.
"""

from tsjax.agent.config import AgentConfig, AgentError
from tsjax.agent.episode import STATE_OK, Episode, Frame
from tsjax.agent.loop import (Hooks, action_to_plan, no_gain, observe, planner_config,
                              run_episodes, run_pool, stack)
from tsjax.agent.planners import (PLANNERS, Compiled, Planner, PriorFn, ScoreFn,
                                  compile_planner, greedy_actions, make_batch_score,
                                  make_plan_fn, make_planner, make_predict, on_mesh,
                                  random_actions, random_rows, search_config,
                                  uniform_prior_fn)
from tsjax.agent.rules import STACKED_Z, Failures, failures
from tsjax.agent.weighted import Weighted
from tsjax.mcts.inspect import (MASKED, BranchNode, best_branch, branch_images,
                                prior_top_actions, to_uint8, top_branches, tree_summary)
from tsjax.world.bounds import body_points, off_workspace

__all__ = [
    "MASKED", "PLANNERS", "STACKED_Z", "STATE_OK",
    "AgentConfig", "AgentError", "BranchNode", "Compiled", "Episode", "Failures", "Frame",
    "Hooks", "Planner", "PriorFn", "ScoreFn", "Weighted",
    "action_to_plan", "best_branch", "body_points", "branch_images", "compile_planner",
    "failures", "greedy_actions", "make_batch_score", "make_plan_fn", "make_planner",
    "make_predict", "no_gain", "observe", "off_workspace", "planner_config", "on_mesh", "prior_top_actions",
    "random_actions", "random_rows", "run_episodes", "run_pool", "search_config", "stack",
    "to_uint8", "top_branches", "tree_summary", "uniform_prior_fn",
]
