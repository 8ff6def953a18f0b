"""The TTU-style dataset's format on disk (DESIGN.md, "Dataset"): what the writer
(``tsjax.data.shards``) and the reader (``tsjax.data.store``) agree on.

A dataset is a folder with ``MANIFEST`` (``FORMAT``, ``SCHEMA_VERSION``, the settings, the
object catalog, the templates and splits) and ``shard_XXXXX.npz`` files (``shard_name``)
of whole trajectories each. A dataset made in N parts (``tsjax.data.generation.generate``'s
``part``) holds, until its last shard is written, one ``manifest.part-I-of-N.json``
(``part_manifest_name``) per part instead: the settings and the part's shards.

Per-shard arrays (n trajectories, T frames, N = ``max_objects``, padded):
  rgb [n,T,H,W_,3] uint8, depth [n,T,H,W_] float16 (metres), seg [n,T,H,W_] int8 (-1 nothing,
  0 table, i + 1 object i), scores [n,T] float32, poses [n,T,N,7] float32 (x, y, z, qx, qy,
  qz, qw; zeros for padding), categories [n,N] int16 (index into the manifest's
  ``categories``; -1 padding), instance_ids [n,N] int16, num_objects [n] int16,
  actions [n,T-1,4] int32 (object, grid row, grid col, rotation bin: the move from frame t to
  t + 1), actions_metric [n,T-1,3] float32 (x, y metres, yaw degrees of the place pose),
  template [n] int32, environment [n] int8, split [n] int8 (0 train, 1 val), index [n] int64.
"""

from __future__ import annotations

import json
import re

import numpy as np

SCHEMA_VERSION = 1
FORMAT = "tsjax-ttu"
MANIFEST = "manifest.json"
SPLITS = ("train", "val")  # ``split`` codes 0, 1

# name -> (dtype, shape after the leading n, in terms of T, N, H, W)
ARRAYS = {
    "rgb": (np.uint8, ("T", "H", "W", 3)),
    "depth": (np.float16, ("T", "H", "W")),
    "seg": (np.int8, ("T", "H", "W")),
    "scores": (np.float32, ("T",)),
    "poses": (np.float32, ("T", "N", 7)),
    "categories": (np.int16, ("N",)),
    "instance_ids": (np.int16, ("N",)),
    "num_objects": (np.int16, ()),
    "actions": (np.int32, ("T-1", 4)),
    "actions_metric": (np.float32, ("T-1", 3)),
    "template": (np.int32, ()),
    "environment": (np.int8, ()),
    "split": (np.int8, ()),
    "index": (np.int64, ()),
}


class DatasetError(ValueError):
  """A dataset folder, shard or generation request that cannot be used (one-line message)."""


def read_manifest_file(path: str, verb: str = "reads") -> dict:
  """A manifest file's JSON, checked for this format and schema version (``verb``: what
  this tsjax does with that version, for the message: "reads" or "writes")."""
  try:
    with open(path, encoding="utf-8") as f:
      m = json.load(f)
  except (OSError, ValueError) as e:
    raise DatasetError(f"{path}: unreadable manifest ({type(e).__name__})") from None
  if not isinstance(m, dict) or m.get("format") != FORMAT:
    raise DatasetError(f"{path}: not a {FORMAT} manifest")
  if m.get("schema_version") != SCHEMA_VERSION:
    raise DatasetError(f"{path}: schema version {m.get('schema_version')!r}, this tsjax "
                       f"{verb} version {SCHEMA_VERSION}")
  return m


def shard_name(k: int) -> str:
  return f"shard_{k:05d}.npz"


def part_manifest_name(i: int, n: int) -> str:
  """The manifest of part ``i`` of ``n`` (1-based) of a dataset made in parts."""
  return f"manifest.part-{i}-of-{n}.json"


_PART_MANIFEST = re.compile(r"manifest\.part-([1-9][0-9]*)-of-([1-9][0-9]*)\.json")


def parse_part_manifest_name(name: str) -> tuple[int, int] | None:
  """(i, n) of a file called ``part_manifest_name(i, n)``; None for any other name."""
  m = _PART_MANIFEST.fullmatch(name)
  return (int(m.group(1)), int(m.group(2))) if m else None


def array_shape(name: str, t_len: int, max_objects: int, size: tuple[int, int]) -> tuple:
  """The shape of array ``name`` of ``ARRAYS`` for one trajectory (without the leading n),
  with T = ``t_len`` frames, N = ``max_objects`` and images of ``size`` (H, W_)."""
  h, w = size
  dims = {"T": t_len, "T-1": t_len - 1, "N": max_objects, "H": h, "W": w}
  return tuple(dims.get(d, d) for d in ARRAYS[name][1])
