"""Making a TTU-style dataset folder: ``generate`` (the whole dataset, or part i of n, in
worker processes) and ``merge``.

A folder that already holds the dataset, or parts of it, with the same settings is resumed:
whole shards are kept, leftover ``.tmp`` files removed, missing shards made. N processes
(hosts, a job array) make one dataset as its N parts (``part_shards``), each recording its
settings in a part manifest; the last to finish, or ``merge`` of folders copied together,
writes the manifest one process writes.

Determinism: shard bytes depend only on the settings (``tsjax.data.ttu``,
``tsjax.data.shards``), not on the number of worker processes, nor on the parts a dataset
was made in, nor on interruptions.
"""

from __future__ import annotations

import multiprocessing
import os
import re
from typing import Callable

import numpy as np

from tsjax import camera
from tsjax.cores import local_cores
from tsjax.data import shards, store
from tsjax.data.schema import (FORMAT, MANIFEST, SCHEMA_VERSION, DatasetError,
                               parse_part_manifest_name, part_manifest_name,
                               read_manifest_file, shard_name)
from tsjax.data.ttu import (DEFAULT_SHARD_SIZE, DEFAULT_TRAJECTORIES, T_DEFAULT, GenerateConfig,
                            check_config, settings_diff)


# ---------------------------------------------------------------------------------------
# Parts: N processes (hosts, a job array) making one dataset.

def check_part(part) -> tuple[int, int]:
  """``part = (i, n)``, part i of n, 1-based; raises DatasetError unless 1 <= i <= n.

  A part of more parts than the dataset has shards may hold none, and is valid.
  """
  ok = (isinstance(part, (tuple, list)) and len(part) == 2
        and all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in part))
  if not ok or not 1 <= part[0] <= part[1]:
    raise DatasetError(f"part {part!r}: expected (I, N), part I of N with 1 <= I <= N")
  return int(part[0]), int(part[1])


def part_shards(cfg: GenerateConfig, part: tuple[int, int]) -> range:
  """The shards of part (i, n): ``range(floor((i - 1)·S / n), floor(i·S / n))`` of the S
  shards, so the n parts are disjoint, contiguous and cover every shard once."""
  i, n = part
  return range((i - 1) * cfg.num_shards // n, i * cfg.num_shards // n)


def _which_part(k: int, cfg: GenerateConfig, n: int) -> int:
  return next(i for i in range(1, n + 1) if k in part_shards(cfg, (i, n)))


def _part_manifest(cfg: GenerateConfig, part: tuple[int, int], complete: bool) -> dict:
  return {"format": FORMAT, "schema_version": SCHEMA_VERSION, "settings": cfg.settings(),
          "part": list(part), "shards": [shard_name(k) for k in part_shards(cfg, part)],
          "complete": complete}


def _part_manifests(out_dir: str) -> dict[tuple[int, int], str]:
  """(i, n) -> file name of every part manifest in ``out_dir``."""
  found = {}
  for f in sorted(os.listdir(out_dir)):
    part = parse_part_manifest_name(f)
    if part is not None:
      found[part] = f
  return found


def _check_records(out_dir: str, cfg: GenerateConfig, part: tuple[int, int] | None) -> bool:
  """Refuse a folder whose manifest or part manifests record other settings (naming them),
  or parts of another N than ``part``'s; True when the folder holds any record."""
  path = os.path.join(out_dir, MANIFEST)
  records = []
  if os.path.exists(path):
    records.append(("a dataset", store.read_manifest(out_dir)))
  for (i, n), f in _part_manifests(out_dir).items():
    if part is not None and n != part[1]:
      raise DatasetError(f"{out_dir} holds parts of {n} ({f}), not of {part[1]}: the parts "
                         f"of one dataset share N")
    try:
      record = read_manifest_file(os.path.join(out_dir, f), "writes")
    except DatasetError:
      if os.path.exists(os.path.join(out_dir, f)):
        raise
      continue  # merged and removed by a part finishing beside this process
    records.append((f"part {i}/{n} of a dataset", record))
  for what, m in records:
    diff = settings_diff(m.get("settings", {}), cfg.settings())
    if diff:
      raise DatasetError(f"{out_dir} holds {what} made with other settings ({diff}); "
                         f"choose another folder")
  return bool(records)


def _merge_when_whole(out_dir: str, cfg: GenerateConfig) -> dict | None:
  """When every shard is in ``out_dir``: write the dataset's ``MANIFEST`` (the bytes one
  process writes), remove the part manifests and return the manifest; else None.

  Any process may call it at any time: writes are atomic and each writer's bytes are the
  same, so the last part to finish leaves the folder merged.
  """
  if not all(os.path.exists(os.path.join(out_dir, shard_name(k)))
             for k in range(cfg.num_shards)):
    return None
  _check_records(out_dir, cfg, None)  # parts started together may disagree
  manifest = shards.manifest(cfg, complete=True, counts=shards.count_trajectories(out_dir, cfg))
  shards.write_json(os.path.join(out_dir, MANIFEST), manifest)
  for f in _part_manifests(out_dir).values():
    try:
      os.remove(os.path.join(out_dir, f))
    except FileNotFoundError:  # another finishing part removed it
      pass
  return manifest


def merge(out_dir: str) -> dict:
  """Write ``MANIFEST`` of a dataset made in parts whose folders were copied together.

  The settings come from the part manifests (all must agree), every shard must be there
  and whole; the manifest written is the one a single process writes, the part manifests
  and leftover ``.tmp`` files are removed. A merged folder is returned as it is.

  Raises:
    DatasetError: no parts or dataset in the folder, parts that disagree (naming the
      setting), or a missing shard (naming it and its part).
  """
  out_dir = os.fspath(out_dir)
  if not os.path.isdir(out_dir):
    raise DatasetError(f"{out_dir}: no such folder")
  parts = _part_manifests(out_dir)
  if not parts:
    if os.path.exists(os.path.join(out_dir, MANIFEST)):
      m = store.read_manifest(out_dir)
      if m.get("complete"):
        return m
    raise DatasetError(f"{out_dir} holds no part manifests "
                       f"({part_manifest_name(1, 2)}, ...) to merge")
  first = read_manifest_file(os.path.join(out_dir, next(iter(parts.values()))), "writes")
  cfg = GenerateConfig.from_settings(first.get("settings", {}), where=out_dir)
  ns = sorted({n for _, n in parts})
  if len(ns) > 1:
    raise DatasetError(f"{out_dir} holds parts of {ns[0]} and of {ns[1]}: the parts of one "
                       f"dataset share N")
  _check_records(out_dir, cfg, None)
  for k in range(cfg.num_shards):
    if not os.path.exists(os.path.join(out_dir, shard_name(k))):
      i = _which_part(k, cfg, ns[0])
      raise DatasetError(f"{out_dir}: {shard_name(k)} is missing; run part {i}/{ns[0]} "
                         f"(--part {i}/{ns[0]}, same settings) to make it")
  _remove_leftovers(out_dir, lambda f: True)
  return _merge_when_whole(out_dir, cfg)


_TMP = re.compile(r"(.+?)(\.[0-9a-f]{32})?\.tmp")  # final name, writer's tag (_write_json)


def _remove_leftovers(out_dir: str, mine: Callable[[str], bool]) -> None:
  """Remove the ``.tmp`` files of an interrupted run whose final name ``mine`` accepts."""
  for f in os.listdir(out_dir):
    m = _TMP.fullmatch(f)
    if m and mine(m.group(1)):
      os.remove(os.path.join(out_dir, f))


# ---------------------------------------------------------------------------------------
# Generation.

_WORKER: dict = {}


def _worker_renderer(cfg: GenerateConfig):
  key = (cfg.renderer, cfg.size)
  if key not in _WORKER:
    from tsjax import render  # pylint: disable=import-outside-toplevel
    _WORKER[key] = render.get_renderer(cfg.renderer, cfg.size)
  return _WORKER[key]


def _worker_job(args) -> tuple[int, int]:
  out_dir, k, cfg = args
  return k, shards.make_shard(out_dir, k, cfg, _worker_renderer(cfg))


def check_workers(workers) -> int:
  """Worker processes: ``None`` is ``local_cores()``; else a positive integer."""
  if workers is None:
    return local_cores()
  if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
    raise DatasetError(f"workers must be a positive integer, got {workers!r}")
  return int(workers)


def _check_folder(out_dir: str, cfg: GenerateConfig, part: tuple[int, int] | None) -> None:
  if os.path.exists(out_dir) and not os.path.isdir(out_dir):
    raise DatasetError(f"{out_dir} exists and is not a folder")
  if os.path.isdir(out_dir) and not _check_records(out_dir, cfg, part):
    stray = [f for f in os.listdir(out_dir) if not f.endswith(".tmp")]
    if stray:
      raise DatasetError(f"{out_dir} is not empty and holds no {MANIFEST} "
                         f"(e.g. {sorted(stray)[0]}); choose another folder")


def generate(out_dir: str, env: str = "all", trajectories: int = DEFAULT_TRAJECTORIES,
             renderer: str = "pybullet", seed: int = 0, size=camera.DEFAULT_SIZE,
             workers: int | None = None, shard_size: int = DEFAULT_SHARD_SIZE,
             T: int = T_DEFAULT, part: tuple[int, int] | None = None,
             progress: bool = True) -> dict:
  """Write (or finish) a TTU-style dataset, or one part of it, in ``out_dir``.

  A folder that already holds the dataset, or parts of it, with the same settings is
  resumed: whole shards are kept, leftover ``.tmp`` files removed, missing shards made.

  ``part = (i, n)`` (1-based) makes only the shards ``part_shards`` gives part i of n, so
  n processes, each with its own i, make one dataset in one shared folder: each records
  its settings in ``manifest.part-I-of-N.json``, and the one that finds every shard
  written merges them into the ``MANIFEST`` one process writes (the same bytes, as are the
  shards'). Parts made in separate folders and copied together are merged by ``merge``.

  Args:
    workers: processes rendering shards in parallel (None: ``local_cores()``); the bytes
      do not depend on it.
    part: (i, n), or None for every shard.

  Returns:
    The dataset's manifest once it is complete; else (a part, other parts' shards still
    missing) the part's manifest, whose ``"part"`` is ``[i, n]``.

  Raises:
    DatasetError: bad settings, or a folder holding something else (another dataset or a
      part of one made with other settings, named), before anything is written.
  """
  cfg = check_config(GenerateConfig(env=env, trajectories=trajectories, renderer=renderer,
                                    seed=seed, size=tuple(size), shard_size=shard_size, T=T))
  workers = check_workers(workers)
  part = None if part is None else check_part(part)
  out_dir = os.fspath(out_dir)
  _check_folder(out_dir, cfg, part)
  try:  # a renderer that cannot start fails here, before anything is written
    rend = _worker_renderer(cfg)
  except Exception as e:  # pylint: disable=broad-except
    raise DatasetError(f"renderer {cfg.renderer} is unavailable: "
                       f"{str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
  os.makedirs(out_dir, exist_ok=True)
  if part is None:
    mine = range(cfg.num_shards)
    _remove_leftovers(out_dir, lambda f: True)
    shards.write_json(os.path.join(out_dir, MANIFEST), shards.manifest(cfg, complete=False))
  else:  # other parts may be writing their own .tmp files in this folder
    mine = part_shards(cfg, part)
    own = {shard_name(k) for k in mine} | {part_manifest_name(*part)}
    _remove_leftovers(out_dir, own.__contains__)
    part_path = os.path.join(out_dir, part_manifest_name(*part))
    shards.write_json(part_path, _part_manifest(cfg, part, complete=False))
  todo = []
  for k in mine:
    path = os.path.join(out_dir, shard_name(k))
    if os.path.exists(path):
      shards.check_existing_shard(path, cfg, k)
    else:
      todo.append(k)
  total = sum(len(cfg.shard_range(k)) for k in mine)
  from tqdm import tqdm  # pylint: disable=import-outside-toplevel
  name = os.path.basename(os.path.normpath(out_dir))
  bar = tqdm(total=total, initial=total - sum(len(cfg.shard_range(k)) for k in todo),
             unit="traj", disable=not progress,
             desc=f"generate {name}" + (f" part {part[0]}/{part[1]}" if part else ""))
  try:
    if workers == 1 or len(todo) <= 1:
      for k in todo:
        bar.update(shards.make_shard(out_dir, k, cfg, rend))
    else:
      ctx = multiprocessing.get_context("spawn")
      with ctx.Pool(min(workers, len(todo))) as pool:
        for _, count in pool.imap_unordered(_worker_job, [(out_dir, k, cfg) for k in todo]):
          bar.update(count)
  finally:
    bar.close()
  if part is not None:
    shards.write_json(part_path, _part_manifest(cfg, part, complete=True))
  manifest = _merge_when_whole(out_dir, cfg)
  if manifest is None:  # a part, and another part's shards are still missing
    return _part_manifest(cfg, part, complete=True)
  return manifest
