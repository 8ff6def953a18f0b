"""Reading the TTU-style dataset: the split filter, the frames and transitions views, and
the loader's one-line errors."""

import json
import os
import shutil

import numpy as np
import pytest

from tiny_dataset import N_TRAJ, generate
from tsjax.data import schema, store


def test_frames_and_transitions(traj):
  rgb, seg, scores = store.frames(traj)
  assert rgb.shape == (N_TRAJ * 5, 96, 128, 3) and seg.shape == (N_TRAJ * 5, 96, 128)
  np.testing.assert_array_equal(rgb[7], traj.rgb[1, 2])
  np.testing.assert_array_equal(scores[:5], [0, 0.25, 0.5, 0.75, 1])
  tr = store.transitions(traj)
  e = N_TRAJ * 4
  assert tr["s_rgb"].shape == (e, 96, 128, 3) and tr["action"].shape == (e, 4)
  assert tr["s2_seg"].shape == (e, 96, 128)
  np.testing.assert_array_equal(tr["reward"][:8], [0, 0, 0, 1, 0, 0, 0, 1])
  np.testing.assert_array_equal(tr["done"], tr["reward"] == 1)
  assert tr["reward"].dtype == np.float32 and tr["reward"].sum() == N_TRAJ
  # s' of transition k is s of transition k + 1 within a trajectory, and s' of the last
  # is the tidy frame
  np.testing.assert_array_equal(tr["s2_rgb"][0], tr["s_rgb"][1])
  np.testing.assert_array_equal(tr["s2_rgb"][3], traj.rgb[0, 4])
  np.testing.assert_array_equal(tr["action"][5], traj.actions[1, 1])


def test_split_filter(data_dir, traj):
  train, val = store.load(data_dir, "train"), store.load(data_dir, "val")
  assert len(train.index) + len(val.index) == N_TRAJ
  assert (train.split == 0).all() and (val.split == 1).all()


def test_loader_errors(tmp_path, data_dir):
  with pytest.raises(schema.DatasetError, match="no such dataset folder"):
    store.load(tmp_path / "missing")
  (tmp_path / "empty").mkdir()
  with pytest.raises(schema.DatasetError, match="no manifest.json"):
    store.load(tmp_path / "empty")
  with pytest.raises(schema.DatasetError, match="unknown split"):
    store.load(data_dir, "test")

  def copy(name):
    d = tmp_path / name
    shutil.copytree(data_dir, d)
    return d

  def edit_manifest(d, **kw):
    m = json.loads((d / "manifest.json").read_text())
    m.update(kw)
    (d / "manifest.json").write_text(json.dumps(m))

  d = copy("schema")
  edit_manifest(d, schema_version=schema.SCHEMA_VERSION + 1)
  with pytest.raises(schema.DatasetError, match="schema version"):
    store.load(d)
  d = copy("size")
  edit_manifest(d, image_size=[48, 64])
  with pytest.raises(schema.DatasetError, match=r"shard_00000.npz: images are 96x128"):
    store.load(d)
  d = copy("truncated")
  raw = (d / "shard_00001.npz").read_bytes()
  (d / "shard_00001.npz").write_bytes(raw[: len(raw) // 2])
  with pytest.raises(schema.DatasetError, match=r"shard_00001.npz: truncated") as e:
    store.load(d)
  assert "\n" not in str(e.value)
  d = copy("foreign")
  np.savez(d / "shard_00002.npz", rgb=np.zeros((1, 5, 96, 128, 3), np.uint8))
  with pytest.raises(schema.DatasetError, match=r"shard_00002.npz: not a dataset shard"):
    store.load(d)
  d = copy("noshards")
  for f in os.listdir(d):
    if f.endswith(".npz"):
      os.remove(d / f)
  with pytest.raises(schema.DatasetError, match="no shards"):
    store.load(d)
  with pytest.raises(schema.DatasetError, match="not empty and holds no manifest"):
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "notes.txt").write_text("x")
    generate(tmp_path / "junk")
