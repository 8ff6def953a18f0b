"""Making a TTU-style dataset (paper §III): trajectories, shards and the manifest.

A dataset is a folder with ``manifest.json`` and ``shard_XXXXX.npz`` files of ``shard_size``
whole trajectories each (the format is ``tsjax.data.schema``; ``tsjax.data.store`` reads
it). Trajectory i is a messy-to-tidy sequence s_1 .. s_T (T = 5) of one template of one
environment, labelled psi_t = (t - 1) / (T - 1) (Eq. 2, ``tidiness_labels``), with the
tidying move between consecutive frames stored on the default grid and in metres.

Determinism: trajectory i draws all of its randomness from ``np.random.default_rng([seed,
i])``, and shards are written with fixed zip metadata, so the bytes of a dataset depend only
on its settings (not on the number of worker processes, nor on the parts it was made in,
nor on interruptions: a rerun keeps the whole shards already written and makes only the
missing ones). Shards and manifests are written to a ``.tmp`` name and renamed.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import multiprocessing
import os
import re
import uuid
import zipfile
from typing import Callable

import numpy as np

from tsjax import camera, ellipse, geometry, names
from tsjax.data import store
from tsjax.data.schema import (ARRAYS, FORMAT, MANIFEST, SCHEMA_VERSION, SPLITS, DatasetError,
                               array_shape, parse_part_manifest_name, part_manifest_name,
                               read_manifest_file, shard_name)

T_DEFAULT = 5
MAX_OBJECTS = 9  # the largest template has 9 objects
NUM_BINS = 2  # rotation bins of the stored grid actions (the published code's R)
RENDERERS = ("pybullet", "mujoco")
DEFAULT_TRAJECTORIES = 800  # about a minute on 2 shared CPU cores
DEFAULT_SHARD_SIZE = 32


@dataclasses.dataclass(frozen=True)
class GenerateConfig:
  """Everything that decides a dataset's bytes."""

  env: str = "all"
  trajectories: int = DEFAULT_TRAJECTORIES
  renderer: str = "pybullet"
  seed: int = 0
  size: tuple[int, int] = camera.DEFAULT_SIZE
  shard_size: int = DEFAULT_SHARD_SIZE
  T: int = T_DEFAULT
  max_objects: int = MAX_OBJECTS
  grid: tuple[int, int] = camera.DEFAULT_GRID
  num_bins: int = NUM_BINS

  @property
  def num_shards(self) -> int:
    return math.ceil(self.trajectories / self.shard_size)

  def shard_range(self, k: int) -> range:
    return range(k * self.shard_size, min((k + 1) * self.shard_size, self.trajectories))

  def settings(self) -> dict:
    """The manifest's record of these settings (compared when a run is resumed)."""
    return {"environment": self.env, "trajectories": self.trajectories,
            "renderer": self.renderer, "seed": self.seed, "image_size": list(self.size),
            "shard_size": self.shard_size, "T": self.T, "max_objects": self.max_objects,
            "grid": list(self.grid), "rotation_bins": self.num_bins}

  @classmethod
  def from_settings(cls, settings: dict, where: str) -> GenerateConfig:
    """The config whose ``settings()`` are ``settings``; DatasetError (naming ``where``)
    for a record that is not one."""
    try:
      cfg = check_config(cls(
          env=settings["environment"], trajectories=settings["trajectories"],
          renderer=settings["renderer"], seed=settings["seed"],
          size=tuple(settings["image_size"]), shard_size=settings["shard_size"],
          T=settings["T"], max_objects=settings["max_objects"],
          grid=tuple(settings["grid"]), num_bins=settings["rotation_bins"]))
    except (KeyError, TypeError) as e:
      raise DatasetError(f"{where}: incomplete settings record ({e!r})") from None
    if cfg.settings() != settings:
      raise DatasetError(f"{where}: settings record of another form "
                         f"({_settings_diff(settings, cfg.settings())})")
    return cfg


def check_config(cfg: GenerateConfig) -> GenerateConfig:
  """Validate generation settings; raises DatasetError naming the bad one."""
  if cfg.env not in ("all",) + names.BASE_ENVIRONMENTS:
    raise DatasetError(f"unknown environment {cfg.env!r}; expected all, "
                       f"{', '.join(names.BASE_ENVIRONMENTS)}")
  if cfg.renderer not in RENDERERS:
    raise DatasetError(f"unknown renderer {cfg.renderer!r}; expected pybullet or mujoco")
  for name in ("trajectories", "shard_size", "seed"):
    v = getattr(cfg, name)
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
      raise DatasetError(f"{name} must be an integer, got {v!r}")
  if cfg.trajectories < 1:
    raise DatasetError(f"trajectories must be at least 1, got {cfg.trajectories}")
  if cfg.shard_size < 1:
    raise DatasetError(f"shard size must be at least 1, got {cfg.shard_size}")
  if cfg.seed < 0:
    raise DatasetError(f"seed must be non-negative, got {cfg.seed}")
  if cfg.T < 2:
    raise DatasetError(f"T must be at least 2, got {cfg.T}")
  h, w = cfg.size
  if h <= 0 or w <= 0 or 4 * h != 3 * w:
    raise DatasetError(f"image size {h}x{w} must be positive with H:W = 3:4 (e.g. 96x128)")
  return dataclasses.replace(cfg, trajectories=int(cfg.trajectories),
                             shard_size=int(cfg.shard_size), seed=int(cfg.seed),
                             size=(int(h), int(w)))


# ---------------------------------------------------------------------------------------
# One trajectory.

def _grid_action(seg: np.ndarray, move, cfg: GenerateConfig) -> tuple[int, int, int]:
  """(row, col, bin) on the grid of a move, from the moved object's mask in s_{t+1}: the
  cell of its centroid and the bin of its ellipse's major axis; from the pose if the mask
  is empty (fully hidden)."""
  mask = seg == move.obj + 1
  if mask.any():
    e = ellipse.fit_ellipse(mask)
    x, y = camera.pixel_to_table(e.center[0], e.center[1], cfg.size)
    yaw = e.major_yaw_deg
  else:
    x, y, yaw = move.x, move.y, move.yaw
  row, col = camera.table_to_cell(x, y, cfg.size, cfg.grid)
  return int(row), int(col), ellipse.rotation_bin(yaw, cfg.num_bins)


def _pose7(obj) -> list[float]:
  return [float(obj.x), float(obj.y), float(obj.z)] + list(geometry.object_quat(obj))


def tidiness_labels(t_len: int) -> np.ndarray:
  """The paper's Eq. 2, ψ_t = (t - 1) / (T - 1) for t = 1 .. T: [T] float32, 0 for the
  messiest frame s_1 and 1 for the tidy s_T."""
  if t_len < 2:
    raise DatasetError(f"a trajectory needs T >= 2 frames, got {t_len}")
  return np.arange(t_len, dtype=np.float32) / (t_len - 1)


def make_trajectory(index: int, cfg: GenerateConfig, renderer, world=None
                    ) -> dict[str, np.ndarray]:
  """Trajectory ``index`` of a dataset: arrays of ``ARRAYS`` without the leading n.

  All randomness comes from ``np.random.default_rng([cfg.seed, index])``; ``world`` is the
  ``physics.World`` that settles the tidy scene (default: the process-wide one).
  """
  from tsjax.world import arrange, objects, templates  # pylint: disable=import-outside-toplevel

  rng = np.random.default_rng([cfg.seed, index])
  env = (names.BASE_ENVIRONMENTS[index % len(names.BASE_ENVIRONMENTS)] if cfg.env == "all"
         else cfg.env)
  pool = templates.templates_for(env)
  tpl = pool[int(rng.integers(len(pool)))]
  tidy = arrange.tidy_scene(rng, tpl, tpl.split, world=world)
  tidy = arrange.reorder(tidy, [int(k) for k in rng.permutation(len(tidy.objects))])
  scenes, moves = arrange.untidy(rng, tidy, cfg.T)
  n, big_n, t_len = len(tidy.objects), cfg.max_objects, cfg.T
  if n > big_n:
    raise DatasetError(f"template {tpl.id} has {n} objects, more than max_objects={big_n}")
  out = {name: np.zeros(array_shape(name, t_len, big_n, cfg.size), dtype)
         for name, (dtype, _) in ARRAYS.items()}
  for t, scene in enumerate(scenes):
    obs = renderer.render(scene)
    out["rgb"][t] = obs.rgb
    out["depth"][t] = obs.depth.astype(np.float16)
    out["seg"][t] = obs.seg.astype(np.int8)
    out["poses"][t, :n] = [_pose7(o) for o in scene.objects]
  out["scores"][:] = tidiness_labels(t_len)
  cat_index = {c: k for k, c in enumerate(objects.CATEGORY_NAMES)}
  out["categories"][:] = -1
  out["categories"][:n] = [cat_index[o.instance.category] for o in tidy.objects]
  out["instance_ids"][:] = -1
  out["instance_ids"][:n] = [o.instance.instance_id for o in tidy.objects]
  out["num_objects"][...] = n
  for t, m in enumerate(moves):
    out["actions"][t] = (m.obj,) + _grid_action(out["seg"][t + 1], m, cfg)
    out["actions_metric"][t] = (m.x, m.y, m.yaw)
  out["template"][...] = tpl.index
  out["environment"][...] = names.BASE_ENVIRONMENTS.index(env)
  out["split"][...] = SPLITS.index(tpl.split)
  out["index"][...] = index
  return out


# ---------------------------------------------------------------------------------------
# Shards and the manifest on disk.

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


def _write_json(path: str, obj) -> None:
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


def _manifest(cfg: GenerateConfig, complete: bool, counts: dict | None = None) -> dict:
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


def _part_manifest(cfg: GenerateConfig, part: tuple[int, int], complete: bool) -> dict:
  return {"format": FORMAT, "schema_version": SCHEMA_VERSION, "settings": cfg.settings(),
          "part": list(part), "shards": [shard_name(k) for k in part_shards(cfg, part)],
          "complete": complete}


def _counts(out_dir: str, cfg: GenerateConfig) -> dict:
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


def _check_existing_shard(path: str, cfg: GenerateConfig, k: int) -> None:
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


def _part_manifests(out_dir: str) -> dict[tuple[int, int], str]:
  """(i, n) -> file name of every part manifest in ``out_dir``."""
  found = {}
  for f in sorted(os.listdir(out_dir)):
    part = parse_part_manifest_name(f)
    if part is not None:
      found[part] = f
  return found


def _settings_diff(have: dict, want: dict) -> str:
  """The settings that differ, "name have != want; ..." (empty when none do)."""
  return "; ".join(f"{k} {have.get(k)!r} != {v!r}" for k, v in want.items()
                   if have.get(k) != v)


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
    diff = _settings_diff(m.get("settings", {}), cfg.settings())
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
  manifest = _manifest(cfg, complete=True, counts=_counts(out_dir, cfg))
  _write_json(os.path.join(out_dir, MANIFEST), manifest)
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
  return k, make_shard(out_dir, k, cfg, _worker_renderer(cfg))


def local_cores() -> int:
  """The CPU cores this process may run on: its affinity mask where the OS has one (a
  batch scheduler's or ``taskset``'s limit), else every core of the machine."""
  if hasattr(os, "sched_getaffinity"):
    return max(1, len(os.sched_getaffinity(0)))
  return os.cpu_count() or 1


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
    _write_json(os.path.join(out_dir, MANIFEST), _manifest(cfg, complete=False))
  else:  # other parts may be writing their own .tmp files in this folder
    mine = part_shards(cfg, part)
    own = {shard_name(k) for k in mine} | {part_manifest_name(*part)}
    _remove_leftovers(out_dir, own.__contains__)
    part_path = os.path.join(out_dir, part_manifest_name(*part))
    _write_json(part_path, _part_manifest(cfg, part, complete=False))
  todo = []
  for k in mine:
    path = os.path.join(out_dir, shard_name(k))
    if os.path.exists(path):
      _check_existing_shard(path, cfg, k)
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
        bar.update(make_shard(out_dir, k, cfg, rend))
    else:
      ctx = multiprocessing.get_context("spawn")
      with ctx.Pool(min(workers, len(todo))) as pool:
        for _, count in pool.imap_unordered(_worker_job, [(out_dir, k, cfg) for k in todo]):
          bar.update(count)
  finally:
    bar.close()
  if part is not None:
    _write_json(part_path, _part_manifest(cfg, part, complete=True))
  manifest = _merge_when_whole(out_dir, cfg)
  if manifest is None:  # a part, and another part's shards are still missing
    return _part_manifest(cfg, part, complete=True)
  return manifest
