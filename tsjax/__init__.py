"""tsjax: tidiness score-guided MCTS for visual tabletop rearrangement, in pure JAX."""

import os as _os
import sys as _sys

# The partitionable threefry PRNG (JAX's default) takes XLA's CPU compiler ~20-70 s per
# random op on a small machine; the classic stream compiles in < 1 s. tsjax chooses it
# once, here, before any key is made, so every entry point and test draws the same
# streams. Importing tsjax does not import JAX: modules such as ``tsjax.names`` stay light.
if "jax" in _sys.modules:
  _sys.modules["jax"].config.update("jax_threefry_partitionable", False)
else:
  _os.environ["JAX_THREEFRY_PARTITIONABLE"] = "false"

__version__ = "0.1.0"
