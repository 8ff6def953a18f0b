"""tsjax.planning_state: compact PatchScenes plan as the full ones, and stack into batches."""

import numpy as np
import pytest

from tests.test_perception import _observation
from tsjax import perception, planning_state


def _all_states(scene, rng, count=12):
  """The root and ``count`` random states (every object moved to a random cell and bin)."""
  n = scene.valid.shape[0]
  states = [np.asarray(scene.poses)]
  for _ in range(count):
    q = np.asarray(scene.poses).copy()
    moved = rng.uniform(size=n) < 0.6
    q[moved] = np.stack([rng.integers(0, 12, n), rng.integers(0, 16, n),
                         rng.integers(0, 2, n)], -1)[moved]
    states.append(q)
  return np.stack(states)


def test_compact_scene_draws_the_same_states_in_a_quarter_of_the_memory():
  """``compact``: uint8 pixels and a tight patch side; the root is drawn exactly, moved
  objects within the rounding of their rotated colours (half a level of 256), and every
  footprint and validity mask is the same."""
  import jax

  from tsjax import dynamics, validity

  objects = [((35.5, 51.5), 18, 6, 17.0, (200, 30, 30)), ((66.3, 90.6), 14, 6, 60.0, (30, 200, 30))]
  rgb, seg = _observation(objects)
  full = perception.observe(rgb, seg, num_objects_max=4, num_bins=2)
  small = planning_state.compact(full)
  assert small.patches.dtype == np.uint8 and small.background.dtype == np.uint8
  p, p2 = full.patches.shape[-2], small.patches.shape[-2]
  assert p == 64 and p2 < p and (p - p2) % planning_state.patch_quantum((96, 128)) == 0
  nbytes = lambda s: sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(s))
  assert nbytes(small) * 4 < nbytes(full)
  draw = jax.jit(jax.vmap(lambda s, q: dynamics.composite(s, q), (None, 0)))
  states = _all_states(full, np.random.default_rng(0))
  (a, ma), (b, mb) = draw(full, states), draw(small, states)
  np.testing.assert_array_equal(np.asarray(ma), np.asarray(mb))
  np.testing.assert_array_equal(np.asarray(a[0]), np.asarray(b[0]))  # the observation
  np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=0.5 / 255 + 1e-6)
  valid = jax.jit(jax.vmap(lambda s, q: validity.valid_actions(s, q, None, (12, 16), 1),
                           (None, 0)))
  np.testing.assert_array_equal(np.asarray(valid(full, states)), np.asarray(valid(small, states)))


def test_stack_pads_patches_to_the_largest_side_and_draws_each_scene_as_alone():
  import jax

  from tsjax import dynamics

  big = [((35.5, 51.5), 40, 10, 17.0, (200, 30, 30))]
  little = [((46.5, 60.5), 8, 4, 30.0, (30, 30, 200))]
  scenes = [planning_state.compact(perception.observe(*_observation(o), num_objects_max=2))
            for o in (big, little)]
  sides = [s.patches.shape[-2] for s in scenes]
  assert sides[0] > sides[1]
  batch = planning_state.stack(scenes)
  assert batch.patches.shape[-2] == sides[0]
  draw = jax.jit(lambda s, q: dynamics.composite(s, q)[0])
  moved = np.array([[5, 7, 1], [0, 0, 0]], np.int32)
  for i, s in enumerate(scenes):
    one = jax.tree.map(lambda x: x[i], batch)
    for q in (s.poses, moved):
      np.testing.assert_array_equal(np.asarray(draw(one, q)), np.asarray(draw(s, q)))
  with pytest.raises(perception.ObservationError, match="mix patch dtypes"):
    planning_state.stack([scenes[0], perception.observe(*_observation(big), num_objects_max=2)])
