"""The streamed frame store: the same frames as ``store.frames`` by index, only the arrays
asked for, a bounded cache, a resumable sidecar, the prefetch, and scorers trained from it
byte-identical to scorers trained from arrays."""

import dataclasses
import hashlib
import os

import jax
import numpy as np
import pytest

from tiny_dataset import N_TRAJ, generate
from tsjax import config as config_lib
from tsjax import scorer
from tsjax.data import schema, store, stream

SIZE = (48, 64)  # the tiny preset's scorer size: the train step compiles as in test_scorer


@pytest.fixture(scope="module")
def small(tmp_path_factory):
  """(data dir, its trajectories) of the tiny dataset at the tiny preset's image size."""
  d = tmp_path_factory.mktemp("stream") / "ds"
  generate(d, size=SIZE)
  return str(d), store.load(str(d))


def _digest(path):
  with open(path, "rb") as f:
    return hashlib.sha256(f.read()).hexdigest()


def test_reads_are_the_frames_of_store_frames(small, tmp_path):
  data_dir, traj = small
  rgb, seg, psi = store.frames(traj)
  fs = stream.FrameStore(data_dir, str(tmp_path / "side"))
  assert len(fs) == N_TRAJ * 5 and fs.size == SIZE and fs.num_frames == 5
  np.testing.assert_array_equal(fs.psi, psi)
  idx = np.random.default_rng(0).permutation(len(fs))[:11]
  got_rgb, got_seg = fs.read(idx)
  np.testing.assert_array_equal(got_rgb, rgb[idx])
  np.testing.assert_array_equal(got_seg, seg[idx])
  assert got_rgb.dtype == np.uint8 and got_seg.dtype == np.int8
  np.testing.assert_array_equal(fs.environment, np.repeat(traj.environment, 5))
  # A subset is store.frames of the selected trajectories, in the same order.
  keep = np.array([True, False, True, True, False, True])
  sub = fs.subset(keep)
  want = store.frames(store.Trajectories(*(a[keep] for a in traj)))
  np.testing.assert_array_equal(sub.psi, want[2])
  np.testing.assert_array_equal(sub.read(np.arange(len(sub)))[0], want[0])
  with pytest.raises(IndexError, match="frame store"):
    fs.read(np.array([len(fs)]))


def test_only_the_arrays_asked_for_are_decoded(small, tmp_path):
  data_dir, traj = small
  side = str(tmp_path / "side")
  fs = stream.FrameStore(data_dir, side, ("seg",))
  (seg,) = fs.read(np.array([3, 0]))
  np.testing.assert_array_equal(seg, traj.seg.reshape(-1, *SIZE)[[3, 0]])
  header, _, offsets = stream._read_header(os.path.join(side, "shard_00000.seg.frames"))
  assert [a[0] for a in header["arrays"]] == ["seg"] and len(offsets) == 2 * 5 + 1
  # rgb + seg of a frame take far less than its raw bytes (each frame compressed alone).
  both = stream.FrameStore(data_dir, side)
  raw = len(both) * (SIZE[0] * SIZE[1] * 4)
  assert 0 < both.resident_bytes < raw / 4
  with pytest.raises(schema.DatasetError, match="'poses' is not an image array"):
    stream.FrameStore(data_dir, side, ("poses",))


def test_memory_is_bounded_by_the_cache(small, tmp_path):
  """With no room in the cache nothing is held: every read is a pread of its blobs, and
  gives the same frames."""
  data_dir, _ = small
  side = str(tmp_path / "side")
  held = stream.FrameStore(data_dir, side, cache_bytes=1 << 30)
  disk = stream.FrameStore(data_dir, side, cache_bytes=0)
  assert held.resident_bytes > 0 and disk.resident_bytes == 0
  assert all(p.data is None for p in disk._parts)
  idx = np.array([29, 0, 17, 5, 5])
  for a, b in zip(held.read(idx), disk.read(idx)):
    np.testing.assert_array_equal(a, b)


def test_the_sidecar_is_resumable_and_rebuilds_what_is_stale(small, tmp_path):
  data_dir, _ = small
  side = str(tmp_path / "side")
  paths = stream.build_sidecar(data_dir, side)
  assert [os.path.basename(p) for p in paths] == [
      f"shard_0000{k}.rgb-seg.frames" for k in range(3)]
  digests = [_digest(p) for p in paths]
  mtime = os.stat(paths[0]).st_mtime_ns
  os.remove(paths[1])  # an interrupted build: one part missing ...
  with open(paths[2], "r+b") as f:  # ... and one cut short
    f.truncate(os.path.getsize(paths[2]) // 2)
  with open(paths[2] + ".tmp", "wb") as f:  # the leftover of an interrupted write
    f.write(b"partial")  # (replaced by the rebuilt part's own temp file)
  stream.build_sidecar(data_dir, side)
  assert [_digest(p) for p in paths] == digests  # the same bytes again
  assert os.stat(paths[0]).st_mtime_ns == mtime  # the whole part was kept
  assert sorted(f for f in os.listdir(side) if not f.endswith(".tmp")) == sorted(
      os.path.basename(p) for p in paths)


def test_prefetch_keeps_the_order_and_puts_on_the_device():
  loads = []

  def load(i):
    loads.append(i)
    return np.full((2,), i, np.int32)

  out = list(stream.prefetch(load, range(7), workers=3, depth=2))
  assert [int(a[0]) for a in out] == list(range(7))
  assert all(isinstance(a, jax.Array) for a in out)
  it = stream.prefetch(load, range(1000), workers=2, depth=2)
  assert int(next(it)[0]) == 0
  it.close()  # the pending loads are cancelled, the threads stopped
  assert len(loads) < 7 + 20
  host = next(stream.prefetch(load, [3], device_put=False))
  assert isinstance(host, np.ndarray)


def test_a_scorer_trained_from_the_store_equals_one_trained_from_arrays(small, tmp_path):
  """Same frames, same order, same batches: byte-identical checkpoints and predictions."""
  data_dir, traj = small
  rgb, seg, psi = store.frames(traj)
  cfg = dataclasses.replace(config_lib.tiny().scorer, epochs=2, log_every=2)
  a = str(tmp_path / "arrays.ckpt")
  b = str(tmp_path / "store.ckpt")
  params, state, hist_a = scorer.fit(cfg, rgb, seg, psi, a, progress=False)
  fs = stream.FrameStore(data_dir, str(tmp_path / "side"), cache_bytes=0)
  _, _, hist_b = scorer.fit(cfg, fs, ckpt_path=b, progress=False)
  assert hist_a == hist_b and len(hist_a) == 2
  assert _digest(a) == _digest(b)
  np.testing.assert_array_equal(scorer.predict(params, state, fs, batch=16),
                                scorer.predict(params, state, rgb, seg, batch=16))


def test_the_benchmark_of_the_stream(small, tmp_path):
  import shutil

  from experiments.benchmarks import dataset as bench
  data_dir, _ = small
  copy = str(tmp_path / "ds")
  shutil.copytree(data_dir, copy)
  assert bench.stream_frames_per_s(copy, batch=8, passes=1) > 0
  assert len(os.listdir(os.path.join(copy, "frames"))) == 3
