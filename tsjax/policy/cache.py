"""The policy's prepared data on disk: one folder per part of a dataset, made once and
memory-mapped.

``prepare_data`` observes every state of a part of a dataset (``tsjax.data.parts``) once, in
worker processes (``tsjax.policy.preparation``), and keeps its compact scenes
(``tsjax.policy.data``) in a folder named by a digest of what they depend on
(``cache_key``: the dataset's manifest and shard sizes, the part, the grid, bins, patch
sizes and pooling), holding ``key.json`` and one folder of ``.npy`` arrays per dataset
shard, each written under a temporary name and renamed, so an interrupted preparation
leaves whole shards and a rerun does only the missing ones; a folder whose ``key.json``
differs from the expected key is refused. ``load_data`` memory-maps the shards as
``OfflineData``.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil

import numpy as np

from tsjax import perception
from tsjax.config import IQLConfig, PolicyError
from tsjax.cores import local_cores
from tsjax.data import parts, store
from tsjax.policy import preparation
from tsjax.policy.data import OfflineData, Shard, sparse_reward

CACHE_VERSION = 1  # of the compact scenes' layout on disk (part of ``cache_key``)
KEY = "key.json"
MAX_DOWNSAMPLE = 15  # pooled alpha k / f^2 survives uint8 rounding while f^2 < 255
#     rounds it, the value ``perception.observed_patch`` gives a pixel of colour k


def cache_key(data_dir: str, config: IQLConfig, part: str, judge_every: int,
              validity: bool) -> dict:
  """What a part's prepared data depends on: the dataset (its manifest's digest and the
  sizes of its shards), the part (and ``judge_every`` for the training parts), the grid,
  bins, pooling, the observed and encoder patch sizes, whether valid actions are kept, and
  ``CACHE_VERSION``.

  Raises:
    PolicyError: the dataset is unfinished, or its size does not pool by ``downsample``.
  """
  m = store.read_manifest(data_dir)
  if not m.get("complete", False):
    raise PolicyError(f"{data_dir}: the dataset is unfinished")
  with open(os.path.join(data_dir, "manifest.json"), "rb") as f:
    digest = hashlib.sha256(f.read()).hexdigest()
  h, w = m["image_size"]
  size = perception.default_patch_size((h, w))
  f = config.downsample
  if h % f or w % f or size % f or f > MAX_DOWNSAMPLE:
    raise PolicyError(f"IQLConfig.downsample {f} does not pool images {h}x{w} with patches "
                      f"of {size} (it must divide both, at most {MAX_DOWNSAMPLE})")
  shards = [[os.path.basename(p), os.path.getsize(p)] for p in store.shard_paths(data_dir, m)]
  return {"version": CACHE_VERSION, "manifest_sha256": digest, "shards": shards,
          "part": part, "judge_every": judge_every if part != "val" else None,
          "grid": list(config.grid), "num_bins": config.num_bins,
          "downsample": f, "observed_patch": size, "side": size // f,
          "patch_size": config.patch_size, "validity": bool(validity)}


def _folder(cache_dir: str, key: dict) -> str:
  digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
  return os.path.join(cache_dir, f"{key['part']}-{digest}")


def _open_folder(folder: str, key: dict) -> None:
  """Create the part's folder with its key, or check the key of the one there; remove the
  temporary folders an interrupted preparation left (those of processes still running are
  another preparation's, writing).

  Raises:
    PolicyError: the folder holds data prepared for another key.
  """
  path = os.path.join(folder, KEY)
  if os.path.exists(path):
    try:
      with open(path, encoding="utf-8") as f:
        have = json.load(f)
    except (OSError, ValueError):
      have = None
    if have != key:
      raise PolicyError(f"{folder}: holds policy data prepared for another dataset or "
                        "config (its key.json differs); remove the folder")
  else:
    os.makedirs(folder, exist_ok=True)
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "w", encoding="utf-8") as f:
      json.dump(key, f, sort_keys=True)
    os.replace(tmp, path)
  for name in os.listdir(folder):
    if name.startswith(".tmp-") and not _alive(name.rpartition("-")[2]):
      shutil.rmtree(os.path.join(folder, name), ignore_errors=True)


def _alive(pid: str) -> bool:
  """Whether process ``pid`` (a temporary folder's suffix) still runs on this machine."""
  try:
    os.kill(int(pid), 0)
  except (ValueError, ProcessLookupError):
    return False
  except PermissionError:
    return True
  return True


def _part_masks(data_dir: str, m: dict, part: str, judge_every: int) -> list[np.ndarray]:
  """Per dataset shard, [n] bool: its trajectories in ``part`` (``parts.part_mask`` over
  the whole dataset, whose ranks count across shards)."""
  labels = []
  for p in store.shard_paths(data_dir, m):
    try:
      with np.load(p, allow_pickle=False) as z:
        labels.append({k: z[k] for k in ("split", "index", "environment")})
    except Exception as e:  # truncated zip, missing member, foreign file
      raise PolicyError(f"{p}: truncated or unreadable shard ({type(e).__name__})") from None
  cat = {k: np.concatenate([a[k] for a in labels]) for k in ("split", "index", "environment")}
  mask = parts.part_mask(cat["split"], cat["index"], part, judge_every, cat["environment"])
  ends = np.cumsum([len(a["index"]) for a in labels])
  return np.split(mask, ends[:-1])


def prepare_data(data_dir: str, config: IQLConfig, part: str, cache_dir: str,
                 judge_every: int = 2, validity: bool = False, progress: bool = True,
                 chunk: int = 8) -> OfflineData:
  """Observe every state of ``part`` of a dataset once, keep the compact scenes on disk
  (under ``cache_dir``), and load them (``load_data``).

  Dataset shards whose cache shard exists are not observed again; the others run in
  ``config.workers`` processes (0: every local core), one dataset shard per task.

  Args:
    data_dir: a finished dataset folder (``tsjax.data.ttu``).
    config: grid, bins, encoder patch size, pooling (and workers).
    part: "main", "judge" or "val" (``tsjax.data.parts``).
    cache_dir: where prepared parts live (one folder per ``cache_key``).
    judge_every: of the training parts' split (``parts.part_mask``).
    validity: also keep ``validity_lib.valid_actions`` of every state (for evaluation; ~0.1 s
      a state on 2 cores, training does not need it).
    progress: a tqdm bar over the states.
    chunk: states pooled (and checked for valid actions) per jitted call; the last call of
      a shard fills up with copies of its first state, so keep it small.

  Raises:
    PolicyError: the part holds no transitions, a recorded action is off the grid, the
      dataset is unfinished, or the cache folder holds data of another key.
  """
  from tqdm import tqdm  # pylint: disable=import-outside-toplevel

  if part not in parts.PARTS:
    raise PolicyError(f"prepare_data: unknown part {part!r} (expected one of {parts.PARTS})")
  key = cache_key(data_dir, config, part, judge_every, validity)
  folder = _folder(cache_dir, key)
  _open_folder(folder, key)
  m = store.read_manifest(data_dir)
  sources = store.shard_paths(data_dir, m)
  masks = _part_masks(data_dir, m, part, judge_every)
  if not any(k.any() for k in masks):
    raise PolicyError(f"prepare_data: part {part!r} of {data_dir} holds no transitions")
  tasks = [preparation.Task(src, m, keep, folder, config, validity, chunk)
           for src, keep in zip(sources, masks)
           if not os.path.isdir(os.path.join(folder, preparation.shard_dir(src)))]
  per_traj = int(m["T"]) - 1
  bar = tqdm(total=sum(int(t.keep.sum()) for t in tasks) * per_traj, desc=f"policy {part}",
             unit="state", disable=not progress)
  for states in preparation.run(tasks, config.workers or local_cores()):
    bar.update(states)
  bar.close()
  return load_data(folder, [preparation.shard_dir(s) for s in sources])


def _load_array(path: str) -> np.ndarray:
  """A ``.npy`` file memory-mapped (read only); an empty one read as it is."""
  a = np.load(path, mmap_mode="r", allow_pickle=False)
  return a if a.size else np.asarray(a)


def load_data(folder: str, names: list[str]) -> OfflineData:
  """The prepared part in ``folder`` with cache shards ``names`` (in order), memory-mapped.

  Raises:
    PolicyError: a shard is missing or damaged, or the part holds no transitions.
  """
  with open(os.path.join(folder, KEY), encoding="utf-8") as f:
    key = json.load(f)
  shards, counts, action, done = [], [], [], []
  for name in names:
    d = os.path.join(folder, name)
    if not os.path.isdir(d):
      raise PolicyError(f"{folder}: shard {name} is missing (prepare the data again)")
    try:
      with open(os.path.join(d, preparation.SHARD_INFO), encoding="utf-8") as f:
        info = json.load(f)
      arr = {k: _load_array(os.path.join(d, k + ".npy")) for k in
             ("background", "rows", "patches", "crop_at", "crop_size", "crop_origin",
              "pixels", "action", "done")}
      if key["validity"]:
        arr["valid"] = _load_array(os.path.join(d, "valid.npy"))
      ok = arr["rows"].shape[0] == info["states"] == arr["background"].shape[0]
    except (OSError, ValueError, KeyError):
      ok = False
    if not ok:
      raise PolicyError(f"{folder}: shard {name} is damaged (remove it to prepare it again)")
    if arr["rows"].shape[0] == 0:
      continue
    shards.append(Shard(**{k: arr.get(k) for k in Shard._fields}))
    counts.append(arr["rows"].shape[0])
    action.append(np.asarray(arr["action"]))
    done.append(np.asarray(arr["done"]))
  if not shards:
    raise PolicyError(f"{folder}: the prepared part holds no transitions")
  done = np.concatenate(done)
  frame = np.arange(done.size, dtype=np.int32)
  return OfflineData(shards=tuple(shards), start=np.concatenate([[0], np.cumsum(counts)]),
                     side=int(key["side"]),
                     next_frame=np.where(done, frame, frame + 1).astype(np.int32),
                     action=np.concatenate(action).astype(np.int32),
                     reward=sparse_reward(done), done=done)
