"""Training the tidying policy: fit, checkpoints, imitation metrics, ``train_policy``.

``train_policy`` prepares the compact scenes of the planner's part of a dataset's training
split and of its val split (``tsjax.policy.cache``, once per dataset), runs ``fit`` (the
jitted ``tsjax.policy.iql.train_step``, resumable from ``RUN/policy.ckpt``) and reports the
imitation accuracy of the masked policy on the val split (``evaluate_policy``).
Checkpoints hold the whole ``IQLState`` and its ``IQLConfig``; ``load_state`` and
``load_policy`` rebuild the state's NamedTuples from the types the current code expects,
not from the class names stored in the file.

``fit`` is data-parallel over a mesh (``tsjax.parallel.mesh``): each global batch of
``config.batch`` transitions sharded on ``data`` (each process gathers only its rows), the
``IQLState`` replicated; the steps' means run over the global batch. Only process 0
writes checkpoints and prepared data; the others wait for it.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import math
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import parallel
from tsjax.config import IQLConfig, PolicyError
from tsjax.config.policy import RUN_FIELDS
from tsjax.nn import checkpoint
from tsjax.policy import data as data_lib
from tsjax.policy.cache import prepare_data
from tsjax.policy.data import OfflineData, batch_indices
from tsjax.policy.iql import IQLState, init, train_step
from tsjax.policy.network import Network, all_object_maps, patch_input
from tsjax.policy import prior
from tsjax.policy.prior import masked_log_softmax
from tsjax.types import Array


CHECKPOINT = "policy.ckpt"

_train_step = jax.jit(train_step, static_argnames="config")


def config_from_dict(d: dict) -> IQLConfig:
  """An IQLConfig from ``dataclasses.asdict`` / JSON (lists back to tuples)."""
  names = {f.name for f in dataclasses.fields(IQLConfig)}
  unknown = sorted(set(d) - names)
  if unknown:
    raise PolicyError(f"IQLConfig: unknown key {unknown[0]!r}")
  return IQLConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def save_state(path: str, state: IQLState, config: IQLConfig) -> None:
  """Checkpoint the whole training state (atomic, ``tsjax.nn.checkpoint``); every process
  calls it (the state reaches every host, ``parallel.to_host``), process 0 writes and the
  others wait until it has."""
  host = parallel.to_host(state)
  if parallel.is_main():
    checkpoint.save(path, host, dataclasses.asdict(config))
  parallel.barrier(f"policy checkpoint {int(host.step)}")


def load_state(path: str, config: IQLConfig) -> IQLState:
  """Resume: the state saved by ``save_state`` with this exact config (a field the saved
  config lacks, one added to ``IQLConfig`` since, counts as its default; the ``RUN_FIELDS``,
  which do not change what is trained, may differ). The tree is
  rebuilt on the structure of ``init``'s state, so its NamedTuples are the current types
  whatever class names the file stores.

  Raises:
    checkpoint.CheckpointError: missing / corrupt file, or saved with another config.
  """
  like = jax.eval_shape(lambda: init(jax.random.PRNGKey(0), config))
  tree, saved = checkpoint.load(path, like=like)
  saved_config = config_from_dict(saved)
  for field in dataclasses.fields(IQLConfig):
    if field.name in RUN_FIELDS:
      continue
    old, new = getattr(saved_config, field.name), getattr(config, field.name)
    if old != new:
      raise checkpoint.CheckpointError(f"checkpoint {path}: config differs at "
                                       f"{field.name!r}: saved {old!r}, expected {new!r}")
  return jax.tree_util.tree_map(jnp.asarray, tree)


def load_policy(path: str) -> tuple[Network, IQLConfig]:
  """The actor of a policy checkpoint (a file, or a run folder holding ``policy.ckpt``)."""
  if os.path.isdir(path):
    path = os.path.join(path, CHECKPOINT)
  config = config_from_dict(checkpoint.read_config(path))
  state = load_state(path, config)
  return Network(state.actor.params, state.actor.bn), config


def _batches(data: OfflineData, config: IQLConfig, start: int, mesh=None):
  """Yield the batches of steps start .. config.steps - 1, this process's rows of each
  (``parallel.process_rows``) gathered from the memory-mapped data and put on the devices
  by a background thread one step ahead: sharded on ``data`` over ``mesh``, or on the
  default device when ``mesh`` is None."""
  size = data.action.shape[0]
  rows = parallel.process_rows(config.batch) if mesh is not None else slice(None)
  put = (jax.device_put if mesh is None
         else lambda tree: parallel.shard(mesh, tree, config.batch))
  load = lambda step: put(
      data_lib.gather(data, batch_indices(config.seed, step, config.batch, size)[rows]))
  with concurrent.futures.ThreadPoolExecutor(1) as pool:
    nxt = pool.submit(load, start) if start < config.steps else None
    for step in range(start, config.steps):
      batch = nxt.result()
      nxt = pool.submit(load, step + 1) if step + 1 < config.steps else None
      yield batch


def fit(config: IQLConfig, train: OfflineData, run_dir: str | None, key: Array,
        progress: bool = True, mesh=None) -> tuple[IQLState, dict]:
  """Train for ``config.steps`` steps (resuming from ``run_dir/policy.ckpt`` if present),
  data-parallel over ``mesh`` (default ``parallel.mesh()``: every device of every process).

  Batches are ``batch_indices(config.seed, step, ...)``, so an interrupted and resumed run
  takes the same steps as an uninterrupted one, on any mesh. The devices hold one batch of
  compact scenes at a time (``tsjax.policy.data.gather``, prefetched), never the data.
  ``key`` initialises the networks.

  Returns:
    (state as numpy, {step: its metrics as floats} of the steps this call logged: every
    10th, each checkpointed one and the last).

  Raises:
    PolicyError: a loss became NaN / infinite (the last checkpoint is kept).
    ParallelError: the batch does not divide over the mesh's devices.
  """
  from tqdm import tqdm  # pylint: disable=import-outside-toplevel

  mesh = parallel.mesh() if mesh is None else mesh
  parallel.per_device(config.batch, mesh, "policy.batch")
  state = init(key, config)
  path = os.path.join(run_dir, CHECKPOINT) if run_dir else None
  if path and os.path.exists(path):
    state = load_state(path, config)
  state = parallel.replicate(mesh, state)
  logged: dict[int, dict] = {}
  start = int(state.step)
  bar = tqdm(range(start, config.steps), desc="policy", unit="step", disable=not progress,
             initial=start, total=config.steps)
  with contextlib.closing(_batches(train, config, start, mesh)) as batches:
    for step, batch in zip(bar, batches):
      state, m = _train_step(state, batch, config)
      last = step + 1 == config.steps
      if step % 10 == 0 or last or (path and (step + 1) % config.checkpoint_every == 0):
        metrics = {k: float(v) for k, v in parallel.to_host(m).items()}
        logged[step] = metrics
        if not all(math.isfinite(v) for v in metrics.values()):
          raise PolicyError(f"policy: loss is not finite at step {step} ({metrics}); "
                            "training stopped, the last checkpoint is kept")
        bar.set_postfix(v=f"{metrics['v_loss']:.3g}", q=f"{metrics['q_loss']:.3g}",
                        pi=f"{metrics['actor_loss']:.3g}")
      if path and ((step + 1) % config.checkpoint_every == 0 or last):
        if parallel.is_main():
          os.makedirs(run_dir, exist_ok=True)
        save_state(path, state, config)
  bar.close()
  if path and config.steps == 0:
    if parallel.is_main():
      os.makedirs(run_dir, exist_ok=True)
    save_state(path, state, config)
  return parallel.to_host(state), logged


def placement_metrics(logp: Array, valid: Array, action: Array) -> dict:
  """Per-transition imitation hits of the recorded placement (object, cell) under a policy.

  A placement's probability is summed over rotation bins; it is valid when some bin is.

  Args:
    logp: [B, N, Hg, Wg, R] log pi (``masked_log_softmax``).
    valid: [B, N, Hg, Wg, R] bool.
    action: [B, 4] int32 recorded (object, row, col, bin).

  Returns:
    dict of [B] arrays: "top1", "top5" (the recorded placement is valid and ranks first /
    in the first five among the valid ones), "chance_top5" (min(1, 5 / valid placements):
    a uniform policy's top5), "object_top1" (the most probable object is the moved one),
    "chance_object_top1" (1 / objects with a valid placement), "demo_valid" (the recorded
    action itself is valid).
  """
  b = jnp.arange(action.shape[0])
  o, row, col, rot = action[:, 0], action[:, 1], action[:, 2], action[:, 3]
  cell_valid = jnp.any(valid, -1)  # [B, N, Hg, Wg]
  cell = jnp.where(cell_valid, jax.scipy.special.logsumexp(logp, -1), -jnp.inf)
  target = cell[b, o, row, col]
  rank = jnp.sum(cell.reshape(cell.shape[0], -1) > target[:, None], -1)  # strictly better
  ok = cell_valid[b, o, row, col]
  obj = jnp.where(jnp.any(cell_valid, (2, 3)),
                  jax.scipy.special.logsumexp(cell, (2, 3)), -jnp.inf)  # [B, N]
  placements = jnp.sum(cell_valid, (1, 2, 3))
  movable = jnp.sum(jnp.any(cell_valid, (2, 3)), -1)
  return {"top1": ok & (rank < 1), "top5": ok & (rank < 5),
          "chance_top5": jnp.minimum(5.0 / jnp.maximum(placements, 1), 1.0),
          "object_top1": jnp.argmax(obj, -1) == o,
          "chance_object_top1": 1.0 / jnp.maximum(movable, 1),
          "demo_valid": valid[b, o, row, col, rot]}


def _eval_chunk(params: dict, bn: dict, scenes: data_lib.Scenes, patches, valid, action,
                config: IQLConfig):
  small = data_lib.decode_scenes(scenes, config.downsample)
  images = prior.removed_images(small, small.poses, config.grid, locate=config.locate)
  maps, _ = all_object_maps(params, bn, images, patch_input(patches, config.patch_size),
                            config.grid, False, dtype=config.dtype)
  return placement_metrics(masked_log_softmax(maps, valid), valid, action)


_eval_chunk_jit = jax.jit(_eval_chunk, static_argnames="config")


def evaluate_policy(params: dict, bn: dict, data: OfflineData, config: IQLConfig) -> dict:
  """Imitation accuracy of the masked policy on held-out transitions (``data`` prepared with
  ``validity=True``).

  The policy's probability of a placement (object, cell) is summed over rotation bins;
  the recorded (object, cell) is ranked among every valid pair of the state.

  Returns:
    {"top1", "top5": fraction of transitions whose recorded (object, cell) is the best /
    among the 5 best; "chance_top5": the mean of min(1, 5 / number of valid pairs), what a
    uniform policy scores; "object_top1": the most probable object is the moved one, and
    "chance_object_top1" its uniform-policy value; "demo_valid": the recorded action itself
    is valid under the patch-shift dynamics; "transitions"}.

  Raises:
    PolicyError: the data was prepared without validity.
  """
  e = data.action.shape[0]
  out: dict = {}
  for start in range(0, e, config.eval_batch):
    idx = np.arange(start, start + config.eval_batch) % e  # the last chunk wraps around
    keep = min(config.eval_batch, e - start)
    valid = data_lib.valid_of(data, idx)
    scenes, patches = data_lib.scenes_of(data, idx)
    r = _eval_chunk_jit(params, bn, scenes, patches, valid, data.action[idx], config)
    for k, v in r.items():
      out.setdefault(k, []).append(np.asarray(v, np.float64)[:keep])
  metrics = {k: float(np.mean(np.concatenate(v))) for k, v in out.items()}
  metrics["transitions"] = int(e)
  return metrics


CACHE = "policy_cache"  # default folder of prepared policy data, in the dataset's folder


def default_cache_dir(data_dir: str, run_dir: str) -> str:
  """``DATA/policy_cache`` (prepared once per dataset, shared by runs) where the dataset
  folder is writable, else ``RUN/policy_cache``."""
  return os.path.join(data_dir if os.access(data_dir, os.W_OK) else run_dir, CACHE)


def train_policy(config: IQLConfig, data_dir: str, run_dir: str, key: Array | None = None,
                 progress: bool = True, judge_every: int = 2,
                 cache_dir: str | None = None, mesh=None) -> dict:
  """Train the tidying policy on the planner's part of a TTU dataset's training split and
  evaluate it on its val split.

  The planner's part is the one its scorers train on (``tsjax.data.parts.part_mask``
  "main"), so nothing the planner uses has seen a judge trajectory. Checkpoints to
  ``run_dir/policy.ckpt`` (resumable: rerunning continues where it stopped).

  Args:
    config: the IQL config.
    data_dir: a dataset folder (``tsjax.data.ttu``).
    run_dir: where the checkpoint goes.
    key: PRNG key (default ``PRNGKey(config.seed)``). Consumed.
    progress: tqdm bars.
    judge_every: the judge's share of the training split (``TrainConfig.judge_every``).
    cache_dir: where the prepared data goes (default ``default_cache_dir``).
    mesh: the devices ``fit`` runs on (default ``parallel.mesh()``).

  Returns:
    {"top1", "top5", "chance_top5", "object_top1", "demo_valid", "seconds", "steps",
    "train_transitions", "val_transitions", "final_losses" (the metrics of the last step),
    "first_losses" (of step 0, when this call took it: a run resumed past it has none),
    "data_seconds", "data_bytes_per_transition" (the prepared training part on disk)}.
  """
  t0 = time.perf_counter()
  key = jax.random.PRNGKey(config.seed) if key is None else key
  cache_dir = default_cache_dir(data_dir, run_dir) if cache_dir is None else cache_dir

  def prepared() -> tuple[OfflineData, OfflineData]:
    return (prepare_data(data_dir, config, "main", cache_dir, judge_every, progress=progress),
            prepare_data(data_dir, config, "val", cache_dir, validity=True, progress=progress))

  if parallel.is_main():
    train, val = prepared()
  parallel.barrier("policy data")  # prepared by process 0: the others load what it wrote
  if not parallel.is_main():
    train, val = prepared()
  t_data = time.perf_counter() - t0
  state, logged = fit(config, train, run_dir, key, progress, mesh)
  metrics = evaluate_policy(state.actor.params, state.actor.bn, val, config)
  metrics["val_transitions"] = metrics.pop("transitions")
  e = int(train.action.shape[0])
  if 0 in logged:
    metrics["first_losses"] = logged[0]
  metrics.update(train_transitions=e, steps=int(state.step),
                 final_losses=logged[max(logged)] if logged else {},
                 data_seconds=round(t_data, 1),
                 data_bytes_per_transition=round(data_lib.nbytes(train) / e),
                 seconds=round(time.perf_counter() - t0, 1))
  return metrics
