"""tsjax: tidiness score-guided MCTS for visual tabletop rearrangement, in pure JAX."""

__version__ = "0.1.0"
