"""tsjax: tidiness score-guided MCTS for visual tabletop rearrangement, in pure JAX."""

import jax as _jax

# The partitionable threefry PRNG (JAX's default) takes XLA's CPU compiler ~20-70 s per
# random op on a small machine; the classic stream compiles in < 1 s. tsjax sets it once,
# here, before any key is made, so every entry point and test draws the same streams.
_jax.config.update("jax_threefry_partitionable", False)

__version__ = "0.1.0"
