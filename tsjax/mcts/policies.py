"""Priors and rollout policies for the search.

Both have the signature of the IQL policy that plugs in later (paper §V-A/§V-C):
``fn(scenes (batched PatchScene [B, ...]), poses [B, N, 3]) -> logits [B, N, Hg, Wg, R]``.
The search masks invalid actions (``validity.valid_actions``) before sampling, so uniform
logits mean "uniform over the valid actions".
"""

from __future__ import annotations

import jax.numpy as jnp

from tsjax import camera
from tsjax.types import Array, PatchScene


def uniform_prior(scenes: PatchScene, poses: Array,
                  grid: tuple[int, int] = camera.DEFAULT_GRID) -> Array:
  """Uniform logits: [B, N, Hg, Wg, R] zeros (bind ``grid`` with functools.partial)."""
  b, n = poses.shape[:2]
  r = scenes.patches.shape[2]
  return jnp.zeros((b, n) + tuple(grid) + (r,), jnp.float32)


uniform_rollout = uniform_prior  # a uniform random rollout: sample uniformly among valid actions
