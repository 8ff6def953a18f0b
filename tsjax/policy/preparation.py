"""Preparing the policy's cache shards (``tsjax.policy.cache``): every state of one dataset
shard's trajectories in a part observed once (``perception.observe``) and written as compact
scenes (``tsjax.policy.data``), one task per dataset shard, in a pool of worker processes.

A cache shard is a folder of one ``.npy`` per array and ``SHARD_INFO``, written under a
temporary name and renamed, so a shard folder that exists is whole. This is the policy's
only module that reads images through ``tsjax.perception``.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import json
import multiprocessing
import os
import shutil
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import perception
from tsjax import validity as validity_lib  # ``validity`` names a flag here
from tsjax.config import IQLConfig, PolicyError
from tsjax.data import store
from tsjax.policy.prior import pool_scene
from tsjax.types import Array, PatchScene

SHARD_INFO = "shard.json"


def _to_u8(x: Array) -> Array:
  return jnp.round(jnp.clip(x, 0.0, 1.0) * 255.0).astype(jnp.uint8)


def _compact_arrays(scenes: PatchScene, config: IQLConfig, validity: bool) -> dict:
  """The stored arrays of a batch of observed states: pooled background and observed
  patches (``tsjax.policy.data.Scenes``' encoding), encoder patches, pooled origins (and
  valid actions)."""
  small = pool_scene(scenes, config.downsample)
  p = scenes.patches[:, :, 0]
  size = config.patch_size
  if p.shape[2:4] != (size, size):
    p = jax.image.resize(p, (*p.shape[:2], size, size, 4), "linear")
  out = {"background": _to_u8(small.background), "observed": _to_u8(small.observed),
         "origin": small.origin, "patches": _to_u8(p)}
  if validity:
    fp = validity_lib.footprints_batch(scenes, config.grid)
    out["valid"] = jax.vmap(lambda s, f: validity_lib.valid_actions(s, s.poses, f, config.grid))(
        scenes, fp)
  return out


_compact_arrays_batch = jax.jit(_compact_arrays, static_argnames=("config", "validity"))


def crop(observed: np.ndarray) -> tuple[np.ndarray, tuple[int, int]]:
  """One pooled observed patch [S, S, 4] uint8 -> (its crop to the bounding box of alpha > 0,
  (row, col) of the crop's top-left in the patch). Pixels outside carry no alpha and no
  (premultiplied) colour, so pasting the crop pastes the patch."""
  box = perception.mask_box(observed[..., 3] > 0)
  if box is None:
    return observed[:0, :0], (0, 0)
  return observed[box], (box[0].start, box[1].start)


class Task(NamedTuple):
  """One dataset shard to prepare (picklable: it goes to a worker process)."""

  source: str  # dataset shard path
  manifest: dict
  keep: np.ndarray  # [n] bool trajectories of the shard in the part
  folder: str  # the part's cache folder
  config: IQLConfig
  validity: bool
  chunk: int


def _check_actions(act: np.ndarray, traj_index: np.ndarray, t: int, config: IQLConfig,
                   n_max: int, source: str) -> None:
  hg, wg = config.grid
  bad = np.nonzero((act[:, 0] < 0) | (act[:, 0] >= n_max) | (act[:, 1] < 0) | (act[:, 1] >= hg)
                   | (act[:, 2] < 0) | (act[:, 2] >= wg) | (act[:, 3] < 0)
                   | (act[:, 3] >= config.num_bins))[0]
  if bad.size:
    e = int(bad[0])
    raise PolicyError(f"{source}: trajectory {int(traj_index[e // t])} step {e % t} has action "
                      f"{act[e].tolist()} outside N={n_max}, grid {config.grid}, "
                      f"R={config.num_bins}")


def prepare_shard(task: Task) -> int:
  """Observe the states of one dataset shard's trajectories in the part and write their
  compact scenes as one cache shard (a folder renamed into place). Returns the states."""
  cfg = task.config
  a = store.load_shard(task.source, task.manifest)
  traj = store.Trajectories(**{k: a[k][task.keep] for k in store.Trajectories._fields})
  tr = store.transitions(traj)
  e, n_max = tr["action"].shape[0], traj.poses.shape[2]
  act = np.asarray(tr["action"], np.int32)
  _check_actions(act, traj.index, traj.scores.shape[1] - 1, cfg, n_max,
                 os.path.basename(task.source))
  arrays: dict = {k: [] for k in ("background", "valid", "rows", "patches", "crop_at",
                                  "crop_size", "crop_origin", "pixels")}
  objects, at = 0, 0
  for start in range(0, e, task.chunk):
    idx = np.arange(start, start + task.chunk) % e  # the last chunk wraps around: one shape
    keep = min(task.chunk, e - start)
    scenes = [perception.observe(tr["s_rgb"][i], tr["s_seg"][i], n_max, cfg.num_bins,
                                 grid=cfg.grid) for i in idx[:keep]]
    scenes += scenes[:1] * (task.chunk - keep)
    batch = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *scenes)
    out = {k: np.asarray(v)[:keep] for k, v in
           _compact_arrays_batch(batch, cfg, task.validity).items()}
    real = np.asarray(batch.valid)[:keep]
    arrays["background"].append(out["background"])
    if task.validity:
      arrays["valid"].append(out["valid"])
    for i in range(keep):
      row = np.full(n_max, -1, np.int32)
      for slot in np.flatnonzero(real[i]):
        pixels, (r0, c0) = crop(out["observed"][i, slot])
        row[slot] = objects
        objects += 1
        arrays["patches"].append(out["patches"][i, slot])
        arrays["crop_at"].append(at)
        arrays["crop_size"].append(pixels.shape[:2])
        arrays["crop_origin"].append(out["origin"][i, slot] + (r0, c0))
        arrays["pixels"].append(pixels.reshape(-1))
        at += pixels.size
      arrays["rows"].append(row)
  p = (cfg.patch_size, cfg.patch_size, 4)
  h, w = task.manifest["image_size"]
  small = (h // cfg.downsample, w // cfg.downsample, 3)
  final = {
      "background": (np.concatenate(arrays["background"]) if e else
                     np.zeros((0,) + small, np.uint8)),
      "rows": np.asarray(arrays["rows"], np.int32).reshape(e, n_max),
      "patches": np.asarray(arrays["patches"], np.uint8).reshape((objects,) + p),
      "crop_at": np.asarray(arrays["crop_at"], np.int64),
      "crop_size": np.asarray(arrays["crop_size"], np.int32).reshape(objects, 2),
      "crop_origin": np.asarray(arrays["crop_origin"], np.int32).reshape(objects, 2),
      "pixels": (np.concatenate(arrays["pixels"]) if objects else np.zeros(0, np.uint8)),
      "action": act,
      "done": np.asarray(tr["done"], bool),
  }
  if task.validity:
    final["valid"] = (np.concatenate(arrays["valid"]) if e else
                      np.zeros((0, n_max, *cfg.grid, cfg.num_bins), bool))
  _write_shard(task.folder, shard_dir(task.source), final,
               {"source": os.path.basename(task.source), "states": int(e),
                "objects": int(objects)})
  return int(e)


def shard_dir(source: str) -> str:
  """The cache shard folder's name of dataset shard ``source`` (its file name, no suffix)."""
  return os.path.splitext(os.path.basename(source))[0]


def _write_shard(folder: str, name: str, arrays: dict, info: dict) -> None:
  """``folder/name`` holding one ``.npy`` per array and ``SHARD_INFO``, written under a
  temporary name and renamed: a shard folder that exists is whole."""
  tmp = os.path.join(folder, f".tmp-{name}-{os.getpid()}")
  shutil.rmtree(tmp, ignore_errors=True)
  os.makedirs(tmp)
  for k, v in arrays.items():
    np.save(os.path.join(tmp, k + ".npy"), np.ascontiguousarray(v), allow_pickle=False)
  with open(os.path.join(tmp, SHARD_INFO), "w", encoding="utf-8") as f:
    json.dump(info, f, sort_keys=True)
  try:
    os.rename(tmp, os.path.join(folder, name))
  except OSError:  # another preparation of the same cache finished it first
    shutil.rmtree(tmp, ignore_errors=True)
    if not os.path.isdir(os.path.join(folder, name)):
      raise


WORKER_ENV = {"JAX_PLATFORMS": "cpu", "OMP_NUM_THREADS": "1",
              "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"}


@contextlib.contextmanager
def _worker_env():
  """Processes started inside get ``WORKER_ENV``: they never take an accelerator from the
  training process, and each computes on one thread (the pool is the parallelism; threads
  of every worker on every core would contend)."""
  old = {k: os.environ.get(k) for k in WORKER_ENV}
  os.environ.update(WORKER_ENV)
  try:
    yield
  finally:
    for k, v in old.items():
      if v is None:
        del os.environ[k]
      else:
        os.environ[k] = v


def _init_worker() -> None:
  import cv2  # pylint: disable=import-outside-toplevel
  cv2.setNumThreads(1)


def run(tasks: list, workers: int):
  """Yield ``prepare_shard(task)`` of every task: in this process for one worker, else in
  ``workers`` spawned processes (in completion order; a worker that dies raises
  ``BrokenProcessPool`` here rather than leaving the preparation waiting).

  The script that runs this must guard its entry point (``if __name__ == "__main__"``), as
  every spawning program must.
  """
  if workers <= 1 or len(tasks) <= 1:
    for t in tasks:
      yield prepare_shard(t)
    return
  ctx = multiprocessing.get_context("spawn")
  with concurrent.futures.ProcessPoolExecutor(min(workers, len(tasks)), mp_context=ctx,
                                              initializer=_init_worker) as pool:
    with _worker_env():  # the workers start as the tasks are submitted
      futures = [pool.submit(prepare_shard, t) for t in tasks]
    try:
      for done in concurrent.futures.as_completed(futures):
        yield done.result()
    except BaseException:
      pool.shutdown(wait=True, cancel_futures=True)  # finish the running shards, no more
      raise

