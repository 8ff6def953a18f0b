"""A TTU-style dataset's shards and manifest as written (``tsjax.data.shards``): the
manifest's record, the folder's files, and the npz writer's bytes."""

import os
import zipfile

import numpy as np

from tiny_dataset import N_TRAJ
from tsjax.data import schema, shards, store, ttu
from tsjax.world import objects


def test_manifest_and_shards(data_dir):
  m = store.read_manifest(data_dir)
  assert m["schema_version"] == schema.SCHEMA_VERSION and m["complete"]
  assert m["image_size"] == [96, 128] and m["T"] == 5 and m["grid"] == [12, 16]
  assert m["max_objects"] == ttu.MAX_OBJECTS and m["renderer"] == "pybullet"
  assert m["categories"] == list(objects.CATEGORY_NAMES)
  assert len(m["catalog"]) == len(m["categories"])
  assert len(m["templates"]) >= 100
  assert set(m["splits"]) == {"train", "val"} and m["splits"]["val"]
  assert m["shards"] == ["shard_00000.npz", "shard_00001.npz", "shard_00002.npz"]
  assert sorted(os.listdir(data_dir)) == ["manifest.json"] + m["shards"]
  assert sum(sum(c.values()) for c in m["counts"].values()) == N_TRAJ


def test_npz_writer_is_deterministic_and_numpy_readable(tmp_path):
  a = {"b": np.arange(6, dtype=np.int16).reshape(2, 3), "a": np.ones(4, np.float16)}
  shards.write_npz(str(tmp_path / "x.npz"), a)
  shards.write_npz(str(tmp_path / "y.npz"), a)
  assert (tmp_path / "x.npz").read_bytes() == (tmp_path / "y.npz").read_bytes()
  with np.load(tmp_path / "x.npz") as z:
    np.testing.assert_array_equal(z["b"], a["b"])
  with zipfile.ZipFile(tmp_path / "x.npz") as zf:
    assert zf.namelist() == ["a.npy", "b.npy"]
  assert not list(tmp_path.glob("*.tmp"))
