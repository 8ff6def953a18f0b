import numpy as np
import pytest

from tsjax import stages
from tsjax.data import parts


def test_parts_split_each_environment_by_rank_and_stages_reexports_them():
  """Environment 0 has training trajectories of index 5, 1, 3 (ranks 2, 0, 1) and
  environment 1 has 2, 0 (ranks 1, 0); with judge_every = 2 the judge takes rank 1 of each:
  index 3 and 2. Index 4 is val."""
  split = np.array([0, 0, 0, 0, 0, 1])
  index = np.array([5, 1, 3, 2, 0, 4])
  env = np.array([0, 0, 0, 1, 1, 0])
  main = parts.part_mask(split, index, "main", 2, env)
  judge = parts.part_mask(split, index, "judge", 2, env)
  np.testing.assert_array_equal(index[judge], [3, 2])
  np.testing.assert_array_equal(index[main], [5, 1, 0])
  np.testing.assert_array_equal(parts.part_mask(split, index, "val", 2, env), split == 1)
  assert stages.part_mask is parts.part_mask
  with pytest.raises(ValueError, match="unknown part 'all'"):
    parts.part_mask(split, index, "all", 2, env)
