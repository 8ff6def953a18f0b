"""A TTU-style dataset's shards and manifest, written (the format is ``tsjax.data.schema``;
``tsjax.data.store`` reads them).

Shard k holds trajectories ``GenerateConfig.shard_range(k)`` (``make_shard``), written by
``write_npz`` with fixed zip metadata, so the same arrays give the same bytes. The manifest
(``manifest``) records the settings, the object catalog, the templates and splits and, once
every shard is written, the trajectories per environment and split
(``count_trajectories``). Every file is written to a ``.tmp`` name and renamed.
"""

from __future__ import annotations

import io
import json
import os
import uuid
import zipfile

import numpy as np

from tsjax import names
from tsjax.data.schema import (ARRAYS, FORMAT, SCHEMA_VERSION, SPLITS, DatasetError,
                               shard_name)
from tsjax.data.ttu import GenerateConfig, make_trajectory

_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


def write_npz(path: str, arrays: dict[str, np.ndarray]) -> None:
  """``np.savez_compressed``-compatible file with fixed metadata (same arrays -> same bytes),
  written to ``path.tmp`` and renamed."""
  tmp = path + ".tmp"
  with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
    for name in sorted(arrays):
      buf = io.BytesIO()
      np.lib.format.write_array(buf, np.ascontiguousarray(arrays[name]), allow_pickle=False)
      info = zipfile.ZipInfo(name + ".npy", date_time=_ZIP_TIME)
      info.compress_type = zipfile.ZIP_DEFLATED
      info.external_attr = 0o644 << 16
      zf.writestr(info, buf.getvalue(), compresslevel=1)
  os.replace(tmp, path)


def write_json(path: str, obj) -> None:
  """``obj`` as compact sorted JSON, through a temporary file of a name no other process
  uses (parts on other hosts may write the same manifest at the same time) and a rename."""
  tmp = f"{path}.{uuid.uuid4().hex}.tmp"
  with open(tmp, "x", encoding="utf-8") as f:
    f.write(json.dumps(obj, sort_keys=True, separators=(",", ":")))  # one shot: C encoder
    f.write("\n")
  os.replace(tmp, path)


def make_shard(out_dir: str, k: int, cfg: GenerateConfig, renderer) -> int:
  """Generate and write shard k; returns its number of trajectories.

  The shard's scenes settle in a fresh physics world, so a shard's bytes do not depend on
  which process made it or what it made before.
  """
  from tsjax.world import physics  # pylint: disable=import-outside-toplevel
  world = physics.World()
  try:
    trajs = [make_trajectory(i, cfg, renderer, world) for i in cfg.shard_range(k)]
  finally:
    world.close()
  write_npz(os.path.join(out_dir, shard_name(k)),
            {name: np.stack([tr[name] for tr in trajs]) for name in ARRAYS})
  return len(trajs)


def manifest(cfg: GenerateConfig, complete: bool, counts: dict | None = None) -> dict:
  """The dataset's ``MANIFEST`` of settings ``cfg`` (``counts``: of a complete dataset, from
  ``count_trajectories``)."""
  from tsjax.world import objects, templates  # pylint: disable=import-outside-toplevel

  ts = templates.all_templates()
  m = {
      "format": FORMAT,
      "schema_version": SCHEMA_VERSION,
      "settings": cfg.settings(),
      "renderer": cfg.renderer,
      "image_size": list(cfg.size),
      "grid": list(cfg.grid),
      "rotation_bins": cfg.num_bins,
      "T": cfg.T,
      "max_objects": cfg.max_objects,
      "environments": list(names.BASE_ENVIRONMENTS),
      "split_names": list(SPLITS),
      "categories": list(objects.CATEGORY_NAMES),
      "catalog": objects.catalog(),
      "templates": [t.to_json() for t in ts],
      "splits": {s: [t.id for t in ts if t.split == s] for s in SPLITS},
      "shards": [shard_name(k) for k in range(cfg.num_shards)],
      "arrays": {name: [np.dtype(d).name, list(map(str, shape))]
                 for name, (d, shape) in ARRAYS.items()},
      "complete": complete,
  }
  if counts is not None:
    m["counts"] = counts
  return m


def count_trajectories(out_dir: str, cfg: GenerateConfig) -> dict:
  """Trajectories per environment and split, read from the shards' small arrays; each
  shard's ``index`` is checked to be the trajectories its name says."""
  counts = {env: {s: 0 for s in SPLITS} for env in names.BASE_ENVIRONMENTS}
  for k in range(cfg.num_shards):
    path = os.path.join(out_dir, shard_name(k))
    try:
      with np.load(path) as z:
        index, env, split = z["index"], z["environment"], z["split"]
    except Exception as e:  # truncated, foreign or unreadable file
      raise DatasetError(f"{path}: not a whole dataset shard ({type(e).__name__}); "
                         f"delete it to regenerate it") from None
    if not np.array_equal(index, np.arange(cfg.shard_range(k).start,
                                           cfg.shard_range(k).stop)):
      raise DatasetError(f"{path}: holds other trajectories than this dataset's shard {k}; "
                         f"delete it to regenerate it")
    for e, s in zip(env, split):
      counts[names.BASE_ENVIRONMENTS[int(e)]][SPLITS[int(s)]] += 1
  return counts


def check_existing_shard(path: str, cfg: GenerateConfig, k: int) -> None:
  """Refuse (DatasetError, naming ``path``) a file in shard k's place that is not a whole
  shard k of this dataset."""
  try:
    with np.load(path) as z:
      index = z["index"]
      rgb_shape = z["rgb"].shape if "rgb" in z.files else None
  except Exception as e:  # truncated, foreign or unreadable file
    raise DatasetError(f"{path}: not a whole dataset shard ({type(e).__name__}); "
                       f"delete it to regenerate it") from None
  want = np.arange(cfg.shard_range(k).start, cfg.shard_range(k).stop)
  if rgb_shape is None or not np.array_equal(index, want):
    raise DatasetError(f"{path}: holds other trajectories than this dataset's shard {k}; "
                       f"delete it to regenerate it")
