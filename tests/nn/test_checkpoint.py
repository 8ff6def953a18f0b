import os
from typing import NamedTuple

import numpy as np
import pytest

from tsjax.nn import checkpoint, optim
from tsjax.nn.checkpoint import CheckpointError


class Pair(NamedTuple):  # module level, so load can rebuild it by name
  a: np.ndarray
  b: list


def _tree():
  return {
      "params": {"conv": np.arange(24, dtype=np.float32).reshape(2, 3, 4),
                 "stages": [{"w": np.ones((3,), np.float32)}, {"w": np.zeros((0, 2))}]},
      "opt": optim.AdamState(np.int32(3), {"x": np.float32(1.5)}, {"x": np.float32(2.5)}),
      "pair": Pair(np.array([1, 2], np.int16), [np.bool_(True), None]),
      "tup": (np.uint8(7),),
  }


CONFIG = {"model": {"width": 16, "widths": [1, 2]}, "lr": 1e-3, "name": "scorer"}


def _assert_same(a, b):
  import jax
  la, ta = jax.tree_util.tree_flatten(a)
  lb, tb = jax.tree_util.tree_flatten(b)
  assert ta == tb
  for x, y in zip(la, lb):
    assert np.asarray(x).dtype == np.asarray(y).dtype
    np.testing.assert_array_equal(x, y)


def test_round_trip_with_and_without_like(tmp_path):
  path = tmp_path / "ckpt.npz"
  tree = _tree()
  checkpoint.save(path, tree, CONFIG)
  assert sorted(os.listdir(tmp_path)) == ["ckpt.npz"]  # no temporary left behind
  loaded, config = checkpoint.load(path)
  assert config == CONFIG
  _assert_same(loaded, tree)  # NamedTuples, tuples, lists and None rebuilt by themselves
  assert isinstance(loaded["opt"], optim.AdamState) and isinstance(loaded["pair"], Pair)
  loaded, config = checkpoint.load(path, like=tree, config=CONFIG)
  _assert_same(loaded, tree)
  assert checkpoint.read_config(path) == CONFIG  # the config alone, arrays left unread


def test_config_dataclass_and_tuples_compare_as_json(tmp_path):
  from tsjax.nn.resnet import ResNetConfig
  path = tmp_path / "c.npz"
  checkpoint.save(path, {"x": np.zeros(2)}, ResNetConfig(width=8))
  _, config = checkpoint.load(path, config=ResNetConfig(width=8))
  assert config == {"in_channels": 3, "num_outputs": 1000, "width": 8}


def test_missing_file(tmp_path):
  with pytest.raises(CheckpointError, match="no such file"):
    checkpoint.load(tmp_path / "nope.npz")
  with pytest.raises(CheckpointError, match="no such file"):
    checkpoint.read_config(tmp_path / "nope.npz")


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty", "foreign"])
def test_truncated_or_corrupt_file(tmp_path, damage):
  path = tmp_path / "ckpt.npz"
  checkpoint.save(path, _tree(), CONFIG)
  data = path.read_bytes()
  if damage == "truncate":
    path.write_bytes(data[: len(data) // 2])
  elif damage == "garbage":
    path.write_bytes(data[:200] + bytes(len(data) - 400) + data[-200:])
  elif damage == "empty":
    path.write_bytes(b"")
  else:
    np.savez(path, x=np.zeros(3))
  with pytest.raises(CheckpointError) as info:
    checkpoint.load(path)
  message = str(info.value)
  assert "\n" not in message and str(path) in message
  assert ("corrupt" in message) or ("not a tsjax-checkpoint" in message)


def test_config_mismatch_names_the_first_differing_key(tmp_path):
  path = tmp_path / "ckpt.npz"
  checkpoint.save(path, _tree(), CONFIG)
  wrong = {"model": {"width": 32, "widths": [1, 2]}, "lr": 1e-2, "name": "scorer"}
  with pytest.raises(CheckpointError, match=r"'lr': saved 0.001, expected 0.01"):
    checkpoint.load(path, config=wrong)
  with pytest.raises(CheckpointError, match=r"'model.widths\[1\]'"):
    checkpoint.load(path, config=dict(CONFIG, model={"width": 16, "widths": [1, 3]}))
  with pytest.raises(CheckpointError, match=r"'seed': saved '<missing>', expected 0"):
    checkpoint.load(path, config=dict(CONFIG, seed=0))


def test_like_mismatch_names_the_first_differing_leaf(tmp_path):
  path = tmp_path / "ckpt.npz"
  tree = _tree()
  checkpoint.save(path, tree, CONFIG)
  bad_shape = _tree()
  bad_shape["params"]["stages"][0]["w"] = np.ones((4,), np.float32)
  with pytest.raises(CheckpointError, match=r"\['params'\]\['stages'\]\[0\]\['w'\] is "
                                            r"float32\[3\], expected float32\[4\]"):
    checkpoint.load(path, like=bad_shape)
  bad_dtype = _tree()
  bad_dtype["pair"] = Pair(np.array([1, 2], np.int32), [np.bool_(True), None])
  with pytest.raises(CheckpointError, match=r"\['pair'\]\.a"):
    checkpoint.load(path, like=bad_dtype)
  missing = _tree()
  del missing["params"]["conv"]
  with pytest.raises(CheckpointError, match=r"\['params'\]\['stages'\]\[0\]\['w'\]"):
    checkpoint.load(path, like=missing)
  extra = dict(_tree(), zz=np.zeros(1))
  with pytest.raises(CheckpointError, match=r"\['zz'\]"):
    checkpoint.load(path, like=extra)


def test_save_is_atomic_over_an_existing_file(tmp_path, monkeypatch):
  path = tmp_path / "ckpt.npz"
  checkpoint.save(path, {"x": np.zeros(2)}, {"v": 1})

  def fail(*args, **kwargs):
    raise OSError("disk full")

  monkeypatch.setattr(np, "savez", fail)
  with pytest.raises(OSError):
    checkpoint.save(path, {"x": np.ones(2)}, {"v": 2})
  monkeypatch.undo()
  assert sorted(os.listdir(tmp_path)) == ["ckpt.npz"]
  tree, config = checkpoint.load(path)
  assert config == {"v": 1}
  np.testing.assert_array_equal(tree["x"], np.zeros(2))
