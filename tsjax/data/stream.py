"""Streamed, indexable frames of a TTU-style dataset: what the learners read instead of
holding every image in memory (DESIGN.md, "Scale").

A ``FrameStore`` is a dataset folder's frames in the order of ``store.frames`` (trajectory
by trajectory in shard order, t = 1..T within each), optionally restricted to a trajectory
mask, with the small label arrays in memory and the images read on demand. Only the
arrays it is opened with are ever decoded (the scorer's rgb and seg, never depth).

The images live in a sidecar of the dataset: one part file per shard
(``shard_XXXXX.<arrays>.frames``), each frame compressed on its own (zlib, its arrays'
bytes concatenated), written once, atomically (temp file + rename), so an interrupted
build resumes with the parts it finished. Reading frame f is one ``pread`` of its blob and
one decompression: a batch drawn from a global permutation never decodes a whole shard.
Host memory is bounded by ``cache_bytes`` whatever the dataset's size: when the sidecar's
parts together fit in it they are held in memory, otherwise they are read from disk on
demand (the operating system's page cache, not the process, keeps what is hot).

``prefetch`` decodes upcoming batches in background threads and puts them on the devices
(or this process's rows of them, sharded over a mesh) while the caller's previous step
runs.

Part file layout: ``MAGIC`` (8 bytes), the header's length (uint64 little-endian), the
header (JSON: format, arrays, per-frame shapes and dtypes, the source shard's name and
size, the number of frames n), offsets [n + 1] int64 little-endian (blob i is bytes
offsets[i]:offsets[i + 1] after the offsets), then the blobs.
"""

from __future__ import annotations

import collections
import concurrent.futures
import json
import os
import struct
import zlib
from typing import Callable, Iterable, Iterator, NamedTuple, Sequence

import numpy as np

from tsjax.data import schema, store
from tsjax.data.schema import DatasetError

MAGIC = b"TSJXFRM1"
FORMAT = "tsjax-frames"
CODEC_LEVEL = 1  # zlib level: ~0.2 ms per 96x128 frame either way, 40x smaller than raw
IMAGE_ARRAYS = ("rgb", "depth", "seg")


class ArrayFrames(NamedTuple):
  """Frames held as arrays: the in-memory counterpart of ``FrameStore`` (same ``read``)."""

  rgb: np.ndarray  # [F, H, W_, 3] uint8
  seg: np.ndarray  # [F, H, W_] segmentation ids
  psi: np.ndarray  # [F] float32 ψ_t of each frame

  @property
  def size(self) -> tuple[int, int]:
    return tuple(self.rgb.shape[1:3])

  def read(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rgb [B, H, W_, 3], seg [B, H, W_]) of frames ``idx`` [B]."""
    return self.rgb[idx], self.seg[idx]


class _Part(NamedTuple):
  """One shard's part file, its offsets read, its blobs in memory or on disk."""

  path: str
  start: int  # byte offset of blob 0 in the file
  offsets: np.ndarray  # [n + 1] int64 relative to ``start``
  data: memoryview | None  # the blobs, when the store holds them in memory


def part_path(cache_dir: str, shard: str, arrays: Sequence[str]) -> str:
  """The part file of shard file name ``shard`` for ``arrays``."""
  return os.path.join(cache_dir, f"{os.path.splitext(shard)[0]}.{'-'.join(arrays)}.frames")


def _frame_layout(m: dict, arrays: Sequence[str]) -> list[tuple[str, str, tuple]]:
  """[(name, dtype, shape of one frame)] of ``arrays`` under manifest ``m``."""
  out = []
  for name in arrays:
    shape = schema.array_shape(name, m["T"], m["max_objects"], tuple(m["image_size"]))[1:]
    out.append((name, np.dtype(schema.ARRAYS[name][0]).name, tuple(int(s) for s in shape)))
  return out


def _read_header(path: str) -> tuple[dict, int, np.ndarray]:
  """(header, byte offset of the blobs, offsets [n + 1]) of a part file."""
  with open(path, "rb") as f:
    head = f.read(16)
    if len(head) != 16 or head[:8] != MAGIC:
      raise DatasetError(f"{path}: not a frame sidecar part")
    (length,) = struct.unpack("<Q", head[8:])
    header = json.loads(f.read(length).decode("utf-8"))
    n = int(header["frames"])
    offsets = np.frombuffer(f.read(8 * (n + 1)), "<i8")
  if offsets.shape != (n + 1,):
    raise DatasetError(f"{path}: truncated frame sidecar part")
  return header, 16 + length + 8 * (n + 1), offsets.astype(np.int64)


def _want_header(m: dict, shard_path: str, arrays: Sequence[str], n: int) -> dict:
  return {"format": FORMAT,
          "arrays": [[name, dtype, list(shape)] for name, dtype, shape in _frame_layout(m, arrays)],
          "source": os.path.basename(shard_path), "source_bytes": os.path.getsize(shard_path),
          "frames": int(n)}


def build_part(shard_path: str, m: dict, arrays: Sequence[str], path: str) -> None:
  """Write the part file of one shard (decoding only ``arrays``), atomically."""
  try:
    with np.load(shard_path, allow_pickle=False) as z:
      data = [z[name] for name in arrays]
  except Exception as e:  # truncated zip, missing member, foreign file
    raise DatasetError(f"{shard_path}: truncated or unreadable shard "
                       f"({type(e).__name__})") from None
  layout = _frame_layout(m, arrays)
  n = data[0].shape[0] * data[0].shape[1]
  for a, (name, dtype, shape) in zip(data, layout):
    if a.dtype != np.dtype(dtype) or a.shape[2:] != shape or a.shape[0] * a.shape[1] != n:
      raise DatasetError(f"{shard_path}: array {name!r} is {a.dtype}{list(a.shape)}, "
                         f"frames of {dtype}{list(shape)} expected")
  flat = [a.reshape((n, -1)) for a in data]
  blobs = [zlib.compress(b"".join(f[i].tobytes() for f in flat), CODEC_LEVEL)
           for i in range(n)]
  offsets = np.zeros(n + 1, "<i8")
  offsets[1:] = np.cumsum([len(b) for b in blobs])
  header = json.dumps(_want_header(m, shard_path, arrays, n), sort_keys=True).encode("utf-8")
  tmp = path + ".tmp"
  with open(tmp, "wb") as f:
    f.write(MAGIC + struct.pack("<Q", len(header)) + header + offsets.tobytes())
    for b in blobs:
      f.write(b)
  os.replace(tmp, path)


def _part_is_current(path: str, shard_path: str, m: dict, arrays: Sequence[str],
                     n: int) -> bool:
  if not os.path.exists(path):
    return False
  try:
    header, start, offsets = _read_header(path)
  except (DatasetError, ValueError, KeyError, OSError):
    return False
  return (header == _want_header(m, shard_path, arrays, n)
          and os.path.getsize(path) == start + int(offsets[-1]))


def build_sidecar(data_dir: str, cache_dir: str, arrays: Sequence[str] = ("rgb", "seg"),
                  progress: bool = False) -> list[str]:
  """Write the part files of every whole shard not yet in ``cache_dir`` (resumable: a
  current part is kept, a stale or half-written one rebuilt); returns their paths in shard
  order. Raises DatasetError for an unknown array or an unreadable shard."""
  from tqdm.auto import tqdm  # pylint: disable=import-outside-toplevel

  for name in arrays:
    if name not in IMAGE_ARRAYS:
      raise DatasetError(f"frame store: {name!r} is not an image array ({IMAGE_ARRAYS})")
  m, shards = store.manifest_and_shards(data_dir, "(run experiments.generate first)")
  per_shard = _trajectories_per_shard(shards)
  os.makedirs(cache_dir, exist_ok=True)
  paths = [part_path(cache_dir, os.path.basename(s), arrays) for s in shards]
  todo = [(s, p) for s, p, n in zip(shards, paths, per_shard)
          if not _part_is_current(p, s, m, arrays, n * m["T"])]
  for s, p in tqdm(todo, desc="frame sidecar", disable=not progress or not todo, leave=False):
    build_part(s, m, arrays, p)
  return paths


def _trajectories_per_shard(shards: Sequence[str]) -> list[int]:
  counts = []
  for p in shards:
    try:
      with np.load(p, allow_pickle=False) as z:
        counts.append(int(z["index"].shape[0]))
    except Exception as e:  # truncated zip, missing member, foreign file
      raise DatasetError(f"{p}: truncated or unreadable shard ({type(e).__name__})") from None
  return counts


class FrameStore:
  """The frames of a dataset folder (or of some of its trajectories), read on demand.

  Attributes:
    arrays: the image arrays ``read`` returns, in order (e.g. ("rgb", "seg")).
    size: (H, W_) of the images.
    num_frames: T, frames per trajectory.
    frames: [F] int64 global frame index (trajectory row * T + t - 1) of each frame.
    psi: [F] float32 ψ_t of each frame.
    environment: [F] int8 environment code of each frame (``names.BASE_ENVIRONMENTS``).
    labels: the small per-trajectory arrays of the whole folder (``store.load_labels``).
    cache_bytes: the most bytes of compressed frames held in memory.
  """

  def __init__(self, data_dir: str, cache_dir: str, arrays: Sequence[str] = ("rgb", "seg"),
               cache_bytes: int = 1 << 30, progress: bool = False):
    """Open (building the sidecar's missing parts in ``cache_dir`` first) all frames of
    ``data_dir``.

    Raises:
      DatasetError: a missing or unreadable folder or shard, an unknown array.
    """
    self.arrays = tuple(arrays)
    self.cache_bytes = int(cache_bytes)
    m = store.read_manifest(data_dir)
    paths = build_sidecar(data_dir, cache_dir, self.arrays, progress)
    self.labels = store.load_labels(data_dir)
    self.size = tuple(m["image_size"])
    self.num_frames = int(m["T"])
    self._layout = _frame_layout(m, self.arrays)
    sizes = [os.path.getsize(p) for p in paths]
    resident = sum(sizes) <= self.cache_bytes
    self._parts = []
    part_of, local = [], []
    for k, p in enumerate(paths):
      _, start, offsets = _read_header(p)
      data = None
      if resident:
        with open(p, "rb") as f:
          f.seek(start)
          data = memoryview(f.read())
      self._parts.append(_Part(p, start, offsets, data))
      part_of.append(np.full(len(offsets) - 1, k, np.int32))
      local.append(np.arange(len(offsets) - 1, dtype=np.int64))
    self._part_of = np.concatenate(part_of)  # [F_all] part of each global frame
    self._local = np.concatenate(local)  # [F_all] frame within its part
    if len(self._part_of) != len(self.labels["index"]) * self.num_frames:
      raise DatasetError(f"{data_dir}: the frame sidecar in {cache_dir} disagrees with the "
                         "shards; delete it to rebuild it")
    self.resident_bytes = sum(sizes) if resident else 0
    self._select(np.arange(len(self._part_of), dtype=np.int64))

  def _select(self, frames: np.ndarray) -> None:
    t = self.num_frames
    self.frames = frames
    self.psi = self.labels["scores"].reshape(-1)[frames].astype(np.float32)
    self.environment = self.labels["environment"][frames // t]

  def subset(self, trajectories: np.ndarray) -> "FrameStore":
    """The store restricted to the trajectories where ``trajectories`` [n] bool is True
    (rows of ``labels``), sharing this store's sidecar and memory."""
    trajectories = np.asarray(trajectories, bool)
    if trajectories.shape != self.labels["index"].shape:
      raise ValueError(f"subset: mask of {trajectories.shape}, the store has "
                       f"{self.labels['index'].shape[0]} trajectories")
    view = object.__new__(FrameStore)
    view.__dict__.update(self.__dict__)
    rows = np.flatnonzero(trajectories)
    t = self.num_frames
    view._select((rows[:, None] * t + np.arange(t)).reshape(-1))
    return view

  def __len__(self) -> int:
    return len(self.frames)

  def _blob(self, part: _Part, i: int, fd: int | None) -> bytes:
    lo, hi = int(part.offsets[i]), int(part.offsets[i + 1])
    if part.data is not None:
      return part.data[lo:hi]
    return os.pread(fd, hi - lo, part.start + lo)

  def read(self, idx: np.ndarray) -> tuple[np.ndarray, ...]:
    """The arrays of frames ``idx`` [B] (positions in this store): one array per name in
    ``arrays``, e.g. (rgb [B, H, W_, 3] uint8, seg [B, H, W_] int8)."""
    idx = np.asarray(idx, np.int64)
    if idx.ndim != 1 or (idx.size and (idx.min() < 0 or idx.max() >= len(self.frames))):
      raise IndexError(f"frame store: indices must be a vector in [0, {len(self.frames)})")
    g = self.frames[idx]
    out = [np.empty((len(idx),) + shape, dtype) for _, dtype, shape in self._layout]
    sizes = [a[0].nbytes for a in out] if len(idx) else [0] * len(out)
    by_part = collections.defaultdict(list)
    for j, (p, i) in enumerate(zip(self._part_of[g], self._local[g])):
      by_part[int(p)].append((j, int(i)))
    for p, items in by_part.items():
      part = self._parts[p]
      fd = None if part.data is not None else os.open(part.path, os.O_RDONLY)
      try:
        for j, i in items:
          raw = zlib.decompress(self._blob(part, i, fd))
          at = 0
          for a, size in zip(out, sizes):
            a[j] = np.frombuffer(raw, a.dtype, count=a[j].size, offset=at).reshape(a.shape[1:])
            at += size
      finally:
        if fd is not None:
          os.close(fd)
    return tuple(out)


def prefetch(load: Callable[[object], object], items: Iterable, workers: int = 2,
             depth: int = 2, device_put: bool = True,
             put: Callable[[object], object] | None = None) -> Iterator:
  """``load(item)`` of each item in order, computed ``depth`` items ahead by ``workers``
  background threads and (with ``device_put``) put on the devices before it is yielded:
  by ``put`` (e.g. this process's rows of a batch sharded over a mesh,
  ``tsjax.parallel.shard``), by default on the default device (``jax.device_put``,
  asynchronous).

  Closing the iterator (or an exception in the caller's loop) cancels what is pending.
  """
  import jax  # pylint: disable=import-outside-toplevel

  put = jax.device_put if put is None else put

  def job(item):
    out = load(item)
    return put(out) if device_put else out

  pool = concurrent.futures.ThreadPoolExecutor(max(1, workers), "tsjax-prefetch")
  pending: collections.deque = collections.deque()
  it = iter(items)
  try:
    for item in it:
      pending.append(pool.submit(job, item))
      if len(pending) > depth:
        yield pending.popleft().result()
    while pending:
      yield pending.popleft().result()
  finally:
    for f in pending:
      f.cancel()
    pool.shutdown(wait=True, cancel_futures=True)
