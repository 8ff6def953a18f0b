"""Reading a TTU-style dataset (``tsjax.data.schema``): the manifest, whole shards checked
against it, all trajectories or their labels, and the views the learners take of them.

``load`` gives the ``Trajectories`` of a folder (or of one split), ``load_labels`` only
their small arrays (no image is decompressed); ``frames`` are the scorer's (image, psi_t)
pairs, ``transitions`` the policy's offline-RL tuples (s_t, a_t, s_{t+1}, r_t). These hold
every image in memory; ``tsjax.data.stream.FrameStore`` gives the same frames by index,
decoded on demand. Every problem with a folder or shard is a one-line ``DatasetError``.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

from tsjax.data.schema import ARRAYS, MANIFEST, DatasetError, array_shape, read_manifest_file


class Trajectories(NamedTuple):
  """Trajectories of a dataset, concatenated over shards (n of them)."""

  rgb: np.ndarray  # [n, T, H, W_, 3] uint8
  depth: np.ndarray  # [n, T, H, W_] float16 metres
  seg: np.ndarray  # [n, T, H, W_] int8: -1 nothing, 0 table, i + 1 object i
  scores: np.ndarray  # [n, T] float32 psi_t = (t - 1) / (T - 1)
  poses: np.ndarray  # [n, T, N, 7] float32 (x, y, z, qx, qy, qz, qw)
  categories: np.ndarray  # [n, N] int16 index into manifest["categories"], -1 padding
  instance_ids: np.ndarray  # [n, N] int16
  num_objects: np.ndarray  # [n] int16
  actions: np.ndarray  # [n, T-1, 4] int32 (object, grid row, grid col, rotation bin)
  actions_metric: np.ndarray  # [n, T-1, 3] float32 (x, y metres, yaw degrees)
  template: np.ndarray  # [n] int32 Template.index
  environment: np.ndarray  # [n] int8 index into names.BASE_ENVIRONMENTS
  split: np.ndarray  # [n] int8 0 train, 1 val
  index: np.ndarray  # [n] int64 global trajectory index


def read_manifest(data_dir: str) -> dict:
  """The manifest of a dataset folder, validated (format and schema version)."""
  data_dir = os.fspath(data_dir)
  if not os.path.isdir(data_dir):
    raise DatasetError(f"{data_dir}: no such dataset folder")
  path = os.path.join(data_dir, MANIFEST)
  if not os.path.exists(path):
    raise DatasetError(f"{data_dir}: no {MANIFEST} (not a dataset folder, or empty)")
  m = read_manifest_file(path)
  for key in ("image_size", "T", "max_objects", "shards", "categories"):
    if key not in m:
      raise DatasetError(f"{path}: missing {key!r}")
  return m


def load_shard(path: str, m: dict) -> dict[str, np.ndarray]:
  """One shard's arrays, checked against the manifest (names, dtypes, shapes)."""
  try:
    with np.load(path, allow_pickle=False) as z:
      missing = [name for name in ARRAYS if name not in z.files]
      if missing:
        raise DatasetError(f"{path}: not a dataset shard (no {missing[0]!r} array)")
      arrays = {name: z[name] for name in ARRAYS}
  except DatasetError:
    raise
  except Exception as e:  # truncated zip, bad member, foreign file
    raise DatasetError(f"{path}: truncated or unreadable shard ({type(e).__name__})") from None
  n = arrays["index"].shape[0] if arrays["index"].ndim == 1 else -1
  for name, (dtype, _) in ARRAYS.items():
    a = arrays[name]
    want = (n,) + array_shape(name, m["T"], m["max_objects"], m["image_size"])
    if a.dtype != np.dtype(dtype) or a.shape != want:
      if name == "rgb" and a.ndim == 5 and a.shape[2:4] != tuple(m["image_size"]):
        raise DatasetError(f"{path}: images are {a.shape[2]}x{a.shape[3]} but the manifest "
                           f"says {m['image_size'][0]}x{m['image_size'][1]}")
      raise DatasetError(f"{path}: array {name!r} is {a.dtype}{list(a.shape)}, expected "
                         f"{np.dtype(dtype).name}{list(want)}")
  return arrays


def shard_paths(data_dir: str, m: dict | None = None) -> list[str]:
  """The whole shards present in a dataset folder, in order."""
  m = read_manifest(data_dir) if m is None else m
  return [os.path.join(data_dir, s) for s in m["shards"]
          if os.path.exists(os.path.join(data_dir, s))]


def manifest_and_shards(data_dir: str, what: str) -> tuple[dict, list[str]]:
  """The manifest and the whole shards of a folder; DatasetError if there are none."""
  m = read_manifest(data_dir)
  paths = shard_paths(data_dir, m)
  if not paths:
    raise DatasetError(f"{data_dir}: no shards {what}")
  return m, paths


def load(data_dir: str, split: str = "all") -> Trajectories:
  """All trajectories of a dataset folder (or of one split: "train" or "val"/"unseen").

  Raises DatasetError (one line) for a missing or empty folder, a wrong schema version, a
  truncated or foreign shard, or images whose size disagrees with the manifest.
  """
  if split not in ("all", "train", "val", "unseen"):
    raise DatasetError(f"unknown split {split!r}; expected all, train or val")
  m, paths = manifest_and_shards(data_dir, "(run experiments.generate first)")
  parts = []
  for p in paths:
    a = load_shard(p, m)
    if split != "all":
      keep = a["split"] == (0 if split == "train" else 1)
      a = {k: v[keep] for k, v in a.items()}
    parts.append(a)
  return Trajectories(**{name: np.concatenate([a[name] for a in parts])
                         for name in Trajectories._fields})


LABELS = tuple(name for name in ARRAYS if name not in ("rgb", "depth", "seg"))


def load_labels(data_dir: str) -> dict[str, np.ndarray]:
  """The small arrays of every whole shard (all of ``ARRAYS`` but rgb, depth and seg),
  concatenated, without decompressing any image."""
  _, paths = manifest_and_shards(data_dir, "(run experiments.generate first)")
  parts = []
  for p in paths:
    try:
      with np.load(p, allow_pickle=False) as z:
        parts.append({name: z[name] for name in LABELS})
    except Exception as e:  # truncated zip, missing member, foreign file
      raise DatasetError(f"{p}: truncated or unreadable shard ({type(e).__name__})") from None
  return {name: np.concatenate([a[name] for a in parts]) for name in LABELS}


def frames(traj: Trajectories) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """Every frame with its tidiness label: rgb [F,H,W_,3], seg [F,H,W_], scores [F], F = n*T."""
  n, t = traj.scores.shape
  h, w = traj.rgb.shape[2:4]
  return (traj.rgb.reshape(n * t, h, w, 3), traj.seg.reshape(n * t, h, w),
          traj.scores.reshape(n * t))


def transitions(traj: Trajectories) -> dict[str, np.ndarray]:
  """Offline-RL transitions (s_t, a_t, s_{t+1}, r_t) in the tidying direction (paper §IV-B).

  Returns a dict of E = n * (T - 1) transitions: s_rgb [E,H,W_,3], s_seg [E,H,W_], action
  [E,4] (object, row, col, bin), s2_rgb, s2_seg, reward [E] float32 (1 when s' is the tidy
  frame s_T, else 0), done [E] bool (the same), and num_objects [E].
  """
  n, t = traj.scores.shape
  h, w = traj.rgb.shape[2:4]
  e = n * (t - 1)
  last = np.zeros((n, t - 1), bool)
  last[:, -1] = True
  return {
      "s_rgb": traj.rgb[:, :-1].reshape(e, h, w, 3),
      "s_seg": traj.seg[:, :-1].reshape(e, h, w),
      "action": traj.actions.reshape(e, 4),
      "s2_rgb": traj.rgb[:, 1:].reshape(e, h, w, 3),
      "s2_seg": traj.seg[:, 1:].reshape(e, h, w),
      "reward": last.reshape(e).astype(np.float32),
      "done": last.reshape(e),
      "num_objects": np.repeat(traj.num_objects, t - 1),
  }
