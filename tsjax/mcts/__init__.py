"""Batched Tidiness Score-guided MCTS (paper §V-C) on a preallocated tree, after mctx."""

from tsjax.mcts.policies import uniform_prior, uniform_rollout
from tsjax.mcts.reference import ReferenceOutput, reference_search
from tsjax.mcts.final_move import best_arrangement, root_move, root_moves, subtree_max
from tsjax.mcts.search import (SearchConfig, SearchConfigError, SearchOutput, SearchParams,
                               search, search_trees)
from tsjax.mcts.selection import Selection, select, select_candidate, uct
from tsjax.mcts.tree import NO_ACTION, NO_PARENT, Tree

__all__ = [
    "NO_ACTION", "NO_PARENT", "ReferenceOutput", "SearchConfig",
    "SearchConfigError", "SearchOutput", "SearchParams", "Selection", "Tree",
    "best_arrangement", "reference_search", "root_move", "root_moves", "search", "search_trees",
    "select", "select_candidate", "subtree_max", "uct", "uniform_prior", "uniform_rollout",
]
