"""The policy's prepared data on disk (``tsjax.policy.cache``): resumed, keyed by the
dataset, refusing bad actions and foreign folders, the same from a pool of workers."""

import dataclasses
import json
import os

import jax
import numpy as np
import pytest

from policy_cases import CFG, GRID, SPLIT, fake_trajectories, write_dataset
from tsjax.config import PolicyError
from tsjax.policy import cache as cache_lib
from tsjax.policy import preparation


def test_preparation_resumes_and_refuses_a_foreign_cache(dataset, tmp_path, monkeypatch):
  data_dir, _ = dataset
  cache = str(tmp_path / "cache")
  cache_lib.prepare_data(data_dir, CFG, "main", cache, progress=False)
  (folder,) = [os.path.join(cache, d) for d in os.listdir(cache)]
  assert sorted(os.listdir(folder)) == ["key.json", "shard_00000", "shard_00001"]
  kept = os.path.getmtime(os.path.join(folder, "shard_00000", "rows.npy"))
  # An interrupted preparation: one shard missing, a temporary folder left behind.
  import shutil  # pylint: disable=import-outside-toplevel
  shutil.rmtree(os.path.join(folder, "shard_00001"))
  os.makedirs(os.path.join(folder, ".tmp-shard_00001-999999999"))  # no such process
  os.makedirs(os.path.join(folder, f".tmp-shard_00007-{os.getpid()}"))  # a preparation writing
  done = []
  real = preparation.prepare_shard
  monkeypatch.setattr(preparation, "prepare_shard", lambda t: done.append(t.source) or real(t))
  again = cache_lib.prepare_data(data_dir, CFG, "main", cache, progress=False)
  assert [os.path.basename(s) for s in done] == ["shard_00001.npz"]
  assert os.path.getmtime(os.path.join(folder, "shard_00000", "rows.npy")) == kept
  assert sorted(os.listdir(folder)) == [f".tmp-shard_00007-{os.getpid()}", "key.json",
                                        "shard_00000", "shard_00001"]
  assert again.action.shape[0] == 4
  # Another encoder patch size is another cache folder; a folder whose key differs is
  # refused.
  cache_lib.prepare_data(data_dir, dataclasses.replace(CFG, patch_size=8), "main", cache,
                         progress=False)
  assert len(os.listdir(cache)) == 2
  with open(os.path.join(folder, "shard_00000", "rows.npy"), "wb") as f:
    f.write(b"not an array")
  with pytest.raises(PolicyError, match="shard_00000 is damaged"):
    cache_lib.prepare_data(data_dir, CFG, "main", cache, progress=False)
  with open(os.path.join(folder, "key.json"), "w", encoding="utf-8") as f:
    json.dump({"version": -1}, f)
  with pytest.raises(PolicyError, match="another dataset or config"):
    cache_lib.prepare_data(data_dir, CFG, "main", cache, progress=False)


def test_the_cache_key_follows_the_dataset(dataset, tmp_path):
  """A changed dataset (its manifest or a shard's size) gives another key, hence another
  folder: stale data is never read."""
  data_dir, traj = dataset
  key = cache_lib.cache_key(data_dir, CFG, "main", 2, False)
  other = write_dataset(str(tmp_path / "other"), traj._replace(rgb=traj.rgb // 2), SPLIT)
  assert cache_lib.cache_key(other, CFG, "main", 2, False)["shards"] != key["shards"]
  assert cache_lib.cache_key(data_dir, CFG, "main", 3, False) != key
  with pytest.raises(PolicyError, match="downsample 5"):
    cache_lib.cache_key(data_dir, dataclasses.replace(CFG, downsample=5), "main", 2, False)


def test_a_bad_action_is_refused_with_the_trajectory_named(tmp_path):
  traj = fake_trajectories(n=4, t=3)
  traj.actions[2, 1, 1] = GRID[0]
  data_dir = write_dataset(str(tmp_path / "ds"), traj, SPLIT)
  with pytest.raises(PolicyError, match="shard_00001.npz: trajectory 2 step 1"):
    cache_lib.prepare_data(data_dir, CFG, "main", str(tmp_path / "c"), progress=False)
  only_val = write_dataset(str(tmp_path / "v"), fake_trajectories(n=2, t=3), [1, 1])
  with pytest.raises(PolicyError, match="part 'main' .* holds no transitions"):
    cache_lib.prepare_data(only_val, CFG, "main", str(tmp_path / "c"), progress=False)


@pytest.mark.slow  # spawns two processes that import JAX and compile: ~30 s here
def test_a_pool_of_workers_prepares_what_one_process_does(dataset, tmp_path):
  """Two spawned worker processes write the same cache shards as one process (every other
  test here prepares in one process)."""
  data_dir, _ = dataset
  one = cache_lib.prepare_data(data_dir, CFG, "main", str(tmp_path / "one"), progress=False)
  two = cache_lib.prepare_data(data_dir, dataclasses.replace(CFG, workers=2), "main",
                               str(tmp_path / "two"), progress=False)
  assert len(one.shards) == len(two.shards) == 2
  for a, b in zip(jax.tree_util.tree_leaves(one), jax.tree_util.tree_leaves(two)):
    np.testing.assert_array_equal(a, b)
