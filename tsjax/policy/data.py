"""The policy's offline data: transitions (s_t, a_t, s_{t+1}, r_t) of the TTU trajectories.

Transitions come from ``store.transitions`` in the tidying direction, with the recorded action
(object, row, col, bin) and the sparse reward r_t (``sparse_reward``, paper eq. 4). Every
state of a part of a dataset (``tsjax.data.parts``) is observed once
(``perception.observe``, in a pool of processes) and kept as a *compact scene*: the
background pooled by ``IQLConfig.downsample`` (uint8), each real object's observed RGBA
patch pooled and cut to the bounding box of its footprint (uint8, ``crop``), where that crop
goes in the pooled image, and the object's bin-0 patch at the encoder's size. The images
the networks see, I_{-o_i} of every object and the scene images of s and s', are composited
from these per batch inside the jitted step (``composite``, with ``prior.removed_images``).

On disk (``prepare_data``) a part is a folder named by a digest of what it depends on
(``cache_key``: the dataset's manifest and shard sizes, the part, the grid, bins, patch
sizes and pooling), holding ``key.json`` and one folder of ``.npy`` arrays per dataset
shard, each written under a temporary name and renamed, so an interrupted preparation
leaves whole shards and a rerun does only the missing ones; a folder whose ``key.json``
differs from the expected key is refused. ``load_data`` memory-maps the shards and
``gather`` copies out the compact scenes of one batch (dense: every crop in a buffer of
``OfflineData.side``), so host memory does not grow with the dataset and the device holds
one batch. This is the policy's only module that reads images through
``tsjax.perception``.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import hashlib
import json
import multiprocessing
import os
import shutil
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import dynamics, perception
from tsjax import validity as validity_lib  # ``validity`` names a flag here
from tsjax.config import IQLConfig, PolicyError
from tsjax.data import parts, store
from tsjax.policy.prior import pool_scene, removed_images
from tsjax.types import AS_OBSERVED, Array, PatchScene

CACHE_VERSION = 1  # of the compact scenes' layout on disk (part of ``cache_key``)
KEY = "key.json"
SHARD_INFO = "shard.json"
MAX_DOWNSAMPLE = 15  # pooled alpha k / f^2 survives uint8 rounding while f^2 < 255
#     rounds it, the value ``perception.observed_patch`` gives a pixel of colour k


class Scenes(NamedTuple):
  """Compact scenes of B observed states (every object ``AS_OBSERVED``), dense: what
  compositing their images needs (``scenes_of``)."""

  background: Array  # [B, H', W', 3] uint8 the table without objects, pooled by f
  observed: Array  # [B, N, S, S, 4] uint8 RGBA of each object's pooled observed patch:
  #                  RGB premultiplied by the mask, alpha k / f^2 as round(255 k / f^2)
  origin: Array  # [B, N, 2] int32 top-left pixel of ``observed`` in the pooled image
  objects: Array  # [B, N] bool, real (observed) objects


class SceneBatch(NamedTuple):
  """The transitions of one training step as ``gather`` copies them out (host or device)."""

  scenes: Scenes  # [B] the states s
  next_scenes: Scenes  # [B] the states s'
  patches: Array  # [B, N, p, p, 4] uint8 RGBA bin-0 patches resized to p = patch_size
  action: Array  # [B, 4] int32 (object, row, col, bin) recorded from s to s'
  reward: Array  # [B] float32
  done: Array  # [B] bool


class Batch(NamedTuple):
  """The transitions of one training step with their images (``composite``)."""

  images: Array  # [B, N, H', W', 3 or 4] float32 I_{-o_i} of s (4: o_i's footprint)
  patches: Array  # [B, N, p, p, 4] uint8
  objects: Array  # [B, N] bool
  scene: Array  # [B, H', W', 3] float32 image of s
  next_scene: Array  # [B, H', W', 3] float32 image of s'
  action: Array  # [B, 4] int32
  reward: Array  # [B] float32
  done: Array  # [B] bool


class Shard(NamedTuple):
  """One prepared cache shard (f states, o real objects), arrays memory-mapped."""

  background: np.ndarray  # [f, H', W', 3] uint8
  rows: np.ndarray  # [f, N] int32 slot n's row in the object arrays, -1 for padding
  valid: np.ndarray | None  # [f, N, Hg, Wg, R] bool validity_lib.valid_actions, or None
  patches: np.ndarray  # [o, p, p, 4] uint8 encoder patches
  crop_at: np.ndarray  # [o] int64 offset of the object's crop in ``pixels``
  crop_size: np.ndarray  # [o, 2] int32 (rows, cols) of the crop
  crop_origin: np.ndarray  # [o, 2] int32 top-left pixel of the crop in the pooled image
  pixels: np.ndarray  # [x] uint8 the crops' RGBA pixels, row-major, one after another


class OfflineData(NamedTuple):
  """The transitions of one part of a dataset; state f is the state s of transition f."""

  shards: tuple  # Shard, one per non-empty cache shard, in the dataset's shard order
  start: np.ndarray  # [K + 1] int64 first transition of each shard (the last: F)
  side: int  # S, side of the dense buffers ``gather`` puts each crop in
  next_frame: np.ndarray  # [F] int32 the transition of s' (f itself when done)
  action: np.ndarray  # [F, 4] int32 (object, row, col, bin) recorded from f to s'
  reward: np.ndarray  # [F] float32 r_t, 1 when s' is the tidy frame (``sparse_reward``)
  done: np.ndarray  # [F] bool, s' is the tidy frame


def sparse_reward(done: np.ndarray) -> np.ndarray:
  """r_t of the paper's eq. 4: 1 when the episode ends (s_{t+1} is the tidy frame s_T),
  else 0.

  Args:
    done: [E] bool, s_{t+1} of transition t is the last frame of its trajectory.

  Returns:
    [E] float32.
  """
  return np.asarray(done, bool).astype(np.float32)


# ----------------------------------------------------------------- compositing (device)


def decode_scenes(scenes: Scenes, factor: int) -> PatchScene:
  """Compact scenes -> a batched PatchScene of float images, every object ``AS_OBSERVED``
  (its observed patch at its origin; one rotation bin, unused).

  Colours are k / 255 through ``dynamics.to_unit`` (numpy's float32 division, as
  ``perception.observe`` makes the patches and the background); alpha snaps back to the
  multiple of 1 / f^2 it was stored from (exact while f^2 < 255), so footprints (alpha >
  ``dynamics.ALPHA_ON``) are those of the pooled observation.
  """
  f2 = float(factor * factor)
  x = scenes.observed
  alpha = jnp.round(x[..., 3:].astype(jnp.float32) * (f2 / 255.0)) * (1.0 / f2)
  observed = jnp.concatenate([dynamics.to_unit(x[..., :3]), alpha], -1)
  b, n = scenes.objects.shape
  poses = jnp.zeros((b, n, 3), jnp.int32).at[..., 2].set(AS_OBSERVED)
  return PatchScene(background=dynamics.to_unit(scenes.background),
                    patches=observed[:, :, None], valid=scenes.objects, poses=poses,
                    observed=observed, origin=scenes.origin)


def scene_images(scenes: PatchScene, grid: tuple[int, int]) -> Array:
  """[B, H', W', 3] float32: the composite of every object of each state (V's input)."""
  lay = jax.vmap(dynamics.layers)(scenes)
  return dynamics.paint_batch(lay, scenes.poses[:, None], grid)[0][:, 0]


def composite(batch: SceneBatch, config: IQLConfig) -> Batch:
  """The images of a batch of transitions, from their compact scenes (jit it; config
  static): I_{-o_i} of s for every object (``prior.removed_images``, with o_i's footprint
  as a 4th channel under ``IQLConfig.locate``) and the scene images of s and s'.

  They equal the images of ``perception.observe``'s PatchScene pooled by ``pool_scene`` and
  composited: exactly for ``downsample`` 1 (every stored value is a uint8 of the
  observation), and within 0.5 / 255 per channel otherwise (the pooled RGB of the
  background and the patches is stored rounded to uint8; a composite is a convex
  combination of them, and alphas are exact).
  """
  s = decode_scenes(batch.scenes, config.downsample)
  s2 = decode_scenes(batch.next_scenes, config.downsample)
  images = removed_images(s, s.poses, config.grid, locate=config.locate)
  return Batch(images=images, patches=batch.patches, objects=batch.scenes.objects,
               scene=scene_images(s, config.grid), next_scene=scene_images(s2, config.grid),
               action=batch.action, reward=batch.reward, done=batch.done)


# ------------------------------------------------------------------ gathering (host)


def _locate(data: OfflineData, f: int) -> tuple[Shard, int]:
  k = int(np.searchsorted(data.start, f, side="right")) - 1
  return data.shards[k], f - int(data.start[k])


def scenes_of(data: OfflineData, idx: np.ndarray) -> tuple[Scenes, np.ndarray]:
  """The dense compact scenes of transitions ``idx`` [B] and their encoder patches
  [B, N, p, p, 4] (numpy, copied out of the memory-mapped shards).

  A crop of c rows whose top row is y goes in its S-row buffer at row y - T, with the
  buffer's top row T = min(y, H' - S): a pooled crop starts no higher than row -1 and ends
  inside the image, so the buffer lies in rows [-1, H'), which ``dynamics.paint``'s canvas
  holds; likewise for columns.
  """
  idx = np.asarray(idx)
  sh0 = data.shards[0]
  h, w = sh0.background.shape[1:3]
  n, s = sh0.rows.shape[1], data.side
  p = sh0.patches.shape[1:]
  bg = np.zeros((idx.size, h, w, 3), np.uint8)
  observed = np.zeros((idx.size, n, s, s, 4), np.uint8)
  origin = np.zeros((idx.size, n, 2), np.int32)
  objects = np.zeros((idx.size, n), bool)
  patches = np.zeros((idx.size, n) + p, np.uint8)
  for b, f in enumerate(idx):
    sh, j = _locate(data, int(f))
    bg[b] = sh.background[j]
    for slot, r in enumerate(sh.rows[j]):
      if r < 0:
        continue
      (ch, cw), (y, x) = sh.crop_size[r], sh.crop_origin[r]
      at = int(sh.crop_at[r])
      top, left = min(int(y), h - s), min(int(x), w - s)
      observed[b, slot, y - top:y - top + ch, x - left:x - left + cw] = (
          sh.pixels[at:at + ch * cw * 4].reshape(ch, cw, 4))
      origin[b, slot] = (top, left)
      objects[b, slot] = True
      patches[b, slot] = sh.patches[r]
  return Scenes(bg, observed, origin, objects), patches


def gather(data: OfflineData, idx: np.ndarray) -> SceneBatch:
  """The transitions ``idx`` [B] of ``data`` and the compact scenes of their successors."""
  idx = np.asarray(idx)
  scenes, patches = scenes_of(data, idx)
  next_scenes, _ = scenes_of(data, data.next_frame[idx])
  return SceneBatch(scenes=scenes, next_scenes=next_scenes, patches=patches,
                    action=data.action[idx], reward=data.reward[idx], done=data.done[idx])


def valid_of(data: OfflineData, idx: np.ndarray) -> np.ndarray:
  """[B, N, Hg, Wg, R] bool valid actions of transitions ``idx`` (prepared with validity).

  Raises:
    PolicyError: the data was prepared without validity.
  """
  if data.shards[0].valid is None:
    raise PolicyError("the policy data was prepared without validity (validity=True)")
  out = []
  for f in np.asarray(idx):
    sh, j = _locate(data, int(f))
    out.append(np.asarray(sh.valid[j]))
  return np.stack(out)


def batch_indices(seed: int, step: int, batch: int, size: int) -> np.ndarray:
  """[batch] int32 transitions of step ``step``, uniform with replacement; a function of
  (seed, step) only, so a resumed run draws what an uninterrupted one would."""
  return np.random.default_rng([seed, step]).integers(0, size, batch).astype(np.int32)


def nbytes(data: OfflineData) -> int:
  """Bytes of the prepared arrays of ``data`` (on disk, memory-mapped)."""
  shards = sum(a.nbytes for sh in data.shards for a in sh if a is not None)
  return shards + sum(a.nbytes for a in (data.next_frame, data.action, data.reward,
                                         data.done))


# ---------------------------------------------------------------- preparation (workers)


def _to_u8(x: Array) -> Array:
  return jnp.round(jnp.clip(x, 0.0, 1.0) * 255.0).astype(jnp.uint8)


def _compact_arrays(scenes: PatchScene, config: IQLConfig, validity: bool) -> dict:
  """The stored arrays of a batch of observed states: pooled background and observed
  patches (``Scenes``' encoding), encoder patches, pooled origins (and valid actions)."""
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
  on = observed[..., 3] > 0
  if not on.any():
    return observed[:0, :0], (0, 0)
  rows, cols = np.flatnonzero(on.any(1)), np.flatnonzero(on.any(0))
  r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
  return observed[r0:r1, c0:c1], (int(r0), int(c0))


class _Task(NamedTuple):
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


def _prepare_shard(task: _Task) -> int:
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
  _write_shard(task.folder, _shard_dir(task.source), final,
               {"source": os.path.basename(task.source), "states": int(e),
                "objects": int(objects)})
  return int(e)


def _shard_dir(source: str) -> str:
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


def _run(tasks: list, workers: int):
  """Yield ``_prepare_shard(task)`` of every task: in this process for one worker, else in
  ``workers`` spawned processes (in completion order; a worker that dies raises
  ``BrokenProcessPool`` here rather than leaving the preparation waiting).

  The script that runs this must guard its entry point (``if __name__ == "__main__"``), as
  every spawning program must.
  """
  if workers <= 1 or len(tasks) <= 1:
    for t in tasks:
      yield _prepare_shard(t)
    return
  ctx = multiprocessing.get_context("spawn")
  with concurrent.futures.ProcessPoolExecutor(min(workers, len(tasks)), mp_context=ctx,
                                              initializer=_init_worker) as pool:
    with _worker_env():  # the workers start as the tasks are submitted
      futures = [pool.submit(_prepare_shard, t) for t in tasks]
    try:
      for done in concurrent.futures.as_completed(futures):
        yield done.result()
    except BaseException:
      pool.shutdown(wait=True, cancel_futures=True)  # finish the running shards, no more
      raise


def local_cores() -> int:
  """CPU cores this process may run on."""
  try:
    return len(os.sched_getaffinity(0))
  except AttributeError:
    return os.cpu_count() or 1


# -------------------------------------------------------------------- cache folders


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
  tasks = [_Task(src, m, keep, folder, config, validity, chunk)
           for src, keep in zip(sources, masks)
           if not os.path.isdir(os.path.join(folder, _shard_dir(src)))]
  per_traj = int(m["T"]) - 1
  bar = tqdm(total=sum(int(t.keep.sum()) for t in tasks) * per_traj, desc=f"policy {part}",
             unit="state", disable=not progress)
  for states in _run(tasks, config.workers or local_cores()):
    bar.update(states)
  bar.close()
  return load_data(folder, [_shard_dir(s) for s in sources])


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
      with open(os.path.join(d, SHARD_INFO), encoding="utf-8") as f:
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
