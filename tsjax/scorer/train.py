"""Training the tidiness scorer: the jitted steps (one network, or an ensemble vmapped over
its stacked parameters), the learning-rate schedule, resumable ``fit`` / ``fit_ensemble``
with their checkpoints, and ``load``. Scoring frames is ``tsjax.scorer.predict``.

Frames come from any ``Frames`` source: ``tsjax.data.stream.ArrayFrames`` (arrays in
memory) or a ``tsjax.data.stream.FrameStore`` (decoded on demand); both give the same
batches, so the same weights. Batches are decoded in background threads and put on the
device ahead of the running step (``stream.prefetch``); the losses reach the host every
``config.log_every`` steps and at the end of each epoch.

Training is data-parallel over a mesh (``tsjax.parallel.mesh``: every device of every
process, axis ``data``): each global batch of ``config.batch`` frames is sharded on
``data`` (each process decodes only its rows, ``parallel.process_rows``), the parameters
and the Adam state are replicated, and the jitted step's means (the loss, batch-norm
statistics) run over the global batch. The batches are the same whatever the mesh; on
one device the weights are those of an unsharded step. Only process 0 writes checkpoints
(after the weights reach every host, ``parallel.to_host``).
"""

from __future__ import annotations

import dataclasses
import functools
import os
from typing import Callable, NamedTuple, Protocol, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import config as config_lib
from tsjax import parallel
from tsjax.config import ScorerConfig, StreamConfig
from tsjax.data import stream
from tsjax.nn import checkpoint, optim

from tsjax.scorer.network import (Augment, TrainingDiverged, TrainState, init, optimizer,
                                  targets, train_step)


class Frames(Protocol):
  """What ``fit`` and ``predict`` read: ψ of every frame and a batch of images by index."""

  psi: np.ndarray  # [F] float32 ψ_t

  @property
  def size(self) -> tuple[int, int]: ...  # (H, W_)

  def read(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...  # rgb, seg [B, ...]


class _Member(NamedTuple):
  """One network of ``fit_ensemble`` while it trains."""

  config: ScorerConfig
  path: str  # its checkpoint
  name: str
  key: jax.Array  # [2] the augmentation key; step i uses fold_in(key, i)
  ts: TrainState
  epochs_done: int
  history: list  # mean train loss per finished epoch


def _lr_schedule(config: ScorerConfig, total_steps: int) -> np.ndarray:
  """The learning rate of every step, [total_steps]."""
  if config.schedule == "constant" or total_steps < 2:
    return np.full((total_steps,), config.lr, np.float32)
  warmup = min(int(round(config.warmup * total_steps)), total_steps - 1)
  schedule = optim.warmup_cosine(config.lr, warmup, total_steps)
  return np.asarray(jax.vmap(schedule)(jnp.arange(total_steps)), np.float32)


def _checkpoint_meta(config: ScorerConfig, frames: int, epochs_done: int,
                     history: Sequence[float]) -> dict:
  return {"scorer": config_lib.to_dict(config), "frames": int(frames),
          "epochs_done": int(epochs_done), "train_loss": [float(v) for v in history]}


def _same_recipe(stored, config: ScorerConfig) -> bool:
  """Whether a checkpoint's stored scorer config is ``config`` (keys added to
  ``ScorerConfig`` since it was written take their defaults)."""
  try:
    return config_lib.from_dict(stored, ScorerConfig) == config
  except (config_lib.ConfigError, TypeError, ValueError):
    return False


def load(path: str) -> tuple[dict, dict, ScorerConfig]:
  """(params, state, config) of a scorer checkpoint written by ``fit``.

  Raises:
    CheckpointError: missing, corrupt, or not a scorer checkpoint.
  """
  tree, meta = checkpoint.load(path)
  if not isinstance(meta, dict) or "scorer" not in meta or "params" not in tree:
    raise checkpoint.CheckpointError(f"checkpoint {path}: not a scorer checkpoint")
  return tree["params"], tree["state"], config_lib.from_dict(meta["scorer"], ScorerConfig)


def is_finished(path: str, config: ScorerConfig) -> bool:
  """Whether ``path`` holds a scorer of ``config`` trained for all its epochs."""
  if not os.path.exists(path):
    return False
  _, meta = checkpoint.load(path)
  return _same_recipe(meta.get("scorer"), config) and meta.get("epochs_done") == config.epochs


@functools.partial(jax.jit, static_argnames=("aug", "dtype"))
def ensemble_step(ts: TrainState, rgb: jax.Array, seg: jax.Array, target: jax.Array,
                  key: jax.Array, step: jax.Array, lr: jax.Array, aug: Augment | None,
                  dtype: str = "float32") -> tuple[TrainState, jax.Array]:
  """``network.train_step`` of M networks at once, vmapped over their stacked states.

  Args:
    ts: TrainState whose every leaf has a leading [M] member axis.
    rgb: [M, B, H, W_, 3] uint8, member k's batch in row k.
    seg: [M, B, H, W_] segmentation ids.
    target: [M, B] float32 labels.
    key: [M, 2] each member's augmentation key; this step uses fold_in(key[k], step).
    step: [] int32 the global step (shared).
    lr: [] learning rate of this step (shared: members differ only by their seed).
    aug: augmentation ranges (static), or None.
    dtype: the networks' compute dtype (``ScorerConfig.dtype``, static).

  Returns:
    (new stacked TrainState, losses [M]).
  """
  keys = jax.vmap(jax.random.fold_in, in_axes=(0, None))(key, step)
  one = lambda t, r, s, y, k: train_step(t, r, s, y, k, lr, aug, dtype)
  return jax.vmap(one)(ts, rgb, seg, target, keys)


def _stack(trees):
  return jax.tree_util.tree_map(lambda *a: jnp.stack(a), *trees)


def _unstack(tree, m: int):
  return [jax.tree_util.tree_map(lambda a, k=k: a[k], tree) for k in range(m)]


def _check_frames(frames: Frames, config: ScorerConfig, name: str) -> int:
  n = len(frames.psi)
  if tuple(frames.size) != tuple(config.size):
    raise ValueError(f"{name}: frames are {tuple(frames.size)}, the config wants "
                     f"{config.size}")
  if n < config.batch:
    raise ValueError(f"{name}: {n} frames are fewer than one batch of {config.batch}")
  return n


def _open_member(config: ScorerConfig, path: str, name: str, n: int) -> _Member:
  """A member at its initial weights, or resumed from its checkpoint ``path``."""
  k_init, k_aug = jax.random.split(jax.random.PRNGKey(config.seed))
  params, state = init(k_init, config)
  ts = TrainState(params, state, optimizer().init(params))
  epochs_done, history = 0, []
  if os.path.exists(path):
    tree, meta = checkpoint.load(path, like=ts._asdict())
    if not _same_recipe(meta.get("scorer"), config) or meta.get("frames") != n:
      raise checkpoint.CheckpointError(
          f"checkpoint {path}: made by another {name} config or other data; "
          "choose another run folder")
    ts = TrainState(**jax.tree_util.tree_map(jnp.asarray, tree))
    epochs_done, history = int(meta["epochs_done"]), list(meta["train_loss"])
  return _Member(config, path, name, k_aug, ts, epochs_done, history)


def _batch_reader(frames: Frames, labels: np.ndarray, per_member: bool):
  """idx [M, b] -> the members' batches, the union of their frames decoded once: stacked
  (rgb [M,b,H,W_,3], seg [M,b,H,W_], target [M,b]), or a list of M (rgb, seg, target)."""

  def read(idx):
    union, inverse = np.unique(idx, return_inverse=True)
    rgb, seg = frames.read(union)
    inverse = inverse.reshape(idx.shape)
    if per_member:
      return [(rgb[inv], seg[inv], labels[ids]) for inv, ids in zip(inverse, idx)]
    return rgb[inverse], seg[inverse], labels[idx]

  return read


def _putter(mesh, batch: int, stacked: bool) -> Callable:
  """This process's rows of a step's batches -> global arrays sharded on ``data``: the
  batch axis of the stacked [M, B, ...] arrays, or of each member's [B, ...] ones."""
  if stacked:
    return lambda tree: parallel.shard_along(mesh, tree, 1, batch)
  return lambda tree: parallel.shard(mesh, tree, batch)


def _train_group(group: list[_Member], frames: Frames, labels: np.ndarray, vmap: bool,
                 stream_config: StreamConfig, progress: bool,
                 on_epoch: Callable[[int, list], None] | None, mesh) -> list[_Member]:
  """Train members that have finished the same epochs to the end, one pass over the
  frames a step feeding all, data-parallel over ``mesh``; checkpoint each after every
  epoch (process 0 writes, every process waits for it)."""
  from tqdm.auto import tqdm  # pylint: disable=import-outside-toplevel

  config, n, m = group[0].config, len(labels), len(group)
  b, start = config.batch, group[0].epochs_done
  rows = parallel.process_rows(b)  # this process's block of every global batch
  steps_per_epoch = n // b
  lrs = _lr_schedule(config, steps_per_epoch * config.epochs)
  aug = (Augment(config.translate_px, config.brightness, config.color)
         if config.augment else None)
  stacked = vmap and m > 1
  ts = _stack([g.ts for g in group]) if stacked else [g.ts for g in group]
  ts = parallel.replicate(mesh, ts)
  keys = np.stack([np.asarray(g.key) for g in group])  # [M, 2]
  histories = [list(g.history) for g in group]
  desc = group[0].name if m == 1 else f"{group[0].name} (+{m - 1})"
  for epoch in range(start, config.epochs):
    orders = [np.random.default_rng((g.config.seed, epoch)).permutation(n) for g in group]
    idx = [np.stack([np.sort(o[i * b:(i + 1) * b]) for o in orders])[:, rows]
           for i in range(steps_per_epoch)]  # [M, B / processes] per step
    batches = stream.prefetch(_batch_reader(frames, labels, per_member=not stacked), idx,
                              stream_config.workers, stream_config.prefetch,
                              put=_putter(mesh, b, stacked))
    totals, pending = [0.0] * m, []
    bar = tqdm(total=steps_per_epoch, desc=f"{desc} epoch {epoch + 1}/{config.epochs}",
               disable=not progress, leave=False)
    try:
      for i, batch in enumerate(batches):
        step = epoch * steps_per_epoch + i
        if stacked:
          rgb, seg, y = batch
          ts, value = ensemble_step(ts, rgb, seg, y, keys, np.int32(step), lrs[step], aug,
                                    config.dtype)
        else:
          out = [train_step(t, *one, np.asarray(jax.random.fold_in(k, step)), lrs[step], aug,
                            config.dtype)
                 for t, one, k in zip(ts, batch, keys)]
          ts, value = [o[0] for o in out], [o[1] for o in out]
        pending.append(value)
        if len(pending) == config.log_every or i == steps_per_epoch - 1:
          # [S, M]: the host syncs here only
          values = np.stack([np.reshape(v, (m,)) for v in parallel.to_host(pending)])
          first = step - len(pending) + 1
          bad = np.argwhere(~np.isfinite(values))
          if len(bad):
            s, k = bad[0]
            raise TrainingDiverged(group[k].name, first + int(s), epoch, start)
          for row in values:
            for k, v in enumerate(row):
              totals[k] += float(v)
          bar.update(len(pending))
          bar.set_postfix(loss=f"{values[-1].mean():.4f}", refresh=False)
          pending = []
    finally:
      batches.close()
      bar.close()
    host = parallel.to_host(ts)  # every process takes part
    members = _unstack(host, m) if stacked else host
    for k, g in enumerate(group):
      histories[k].append(totals[k] / steps_per_epoch)
      if parallel.is_main():
        checkpoint.save(g.path, members[k]._asdict(),
                        _checkpoint_meta(g.config, n, epoch + 1, histories[k]))
    parallel.barrier(f"{group[0].name} epoch {epoch + 1}")  # the checkpoints are written
    start = epoch + 1
    if on_epoch is not None:
      on_epoch(epoch + 1, [h[-1] for h in histories])
  members = _unstack(parallel.to_host(ts), m) if stacked else parallel.to_host(ts)
  return [g._replace(ts=t, epochs_done=config.epochs, history=h)
          for g, t, h in zip(group, members, histories)]


def fit_ensemble(configs: Sequence[ScorerConfig], frames: Frames, ckpt_paths: Sequence[str],
                 names: Sequence[str] | None = None, vmap: bool = True,
                 stream_config: StreamConfig = StreamConfig(), progress: bool = True,
                 on_epoch: Callable[[int, list], None] | None = None, mesh=None
                 ) -> list[tuple[dict, dict, list[float]]]:
  """Train M scorers of one recipe (``configs`` differ only by their seed) on the same
  frames together: each step decodes the union of the members' batches once and steps
  all of them, member k visiting exactly the batches ``fit`` would give it alone.

  Members resume from their checkpoints; a finished one is only loaded, and members that
  have finished different numbers of epochs train in groups of equal progress. With
  ``vmap`` the members' steps are one jitted ``ensemble_step`` (equal to training alone up
  to float rounding: XLA computes the vmapped convolutions as grouped ones); without, each
  member's own ``train_step`` runs in turn, giving bitwise the weights of ``fit`` alone.

  Args:
    configs: the members' recipes.
    frames: the training frames (``Frames``).
    ckpt_paths: each member's checkpoint file (created, resumed, overwritten atomically).
    names: what progress bars and errors call each member (default scorer, scorer_1, ...).
    vmap: step the members as one vmapped step.
    stream_config: background decoding threads and prefetch depth.
    progress: show tqdm bars.
    on_epoch: called with (epochs done, [mean loss of the epoch] per member of the group)
      after each epoch's checkpoints.
    mesh: the devices the steps run on, data-parallel (default ``parallel.mesh()``: all
      of every process).

  Returns:
    [(params, state, train loss per epoch)] per member, numpy on every process.

  Raises:
    TrainingDiverged: a non-finite loss, reported at its first step (the checkpoints of
      the last good epoch stay).
    CheckpointError: a checkpoint belongs to another config or other data.
    ParallelError: the batch does not divide over the mesh's devices.
    ValueError: fewer frames than one batch, other image sizes, or recipes that differ by
      more than the seed.
  """
  configs = list(configs)
  names = list(names) if names is not None else [
      "scorer" if k == 0 else f"scorer_{k}" for k in range(len(configs))]
  if not configs or not len(configs) == len(ckpt_paths) == len(names):
    raise ValueError(f"fit_ensemble: {len(configs)} configs, {len(ckpt_paths)} checkpoints "
                     f"and {len(names)} names")
  base = dataclasses.replace(configs[0], seed=0)
  for c, name in zip(configs, names):
    if dataclasses.replace(c, seed=0) != base:
      raise ValueError(f"fit_ensemble: {name}'s recipe differs from {names[0]}'s by more "
                       "than the seed")
  n = _check_frames(frames, configs[0], names[0])
  mesh = parallel.mesh() if mesh is None else mesh
  parallel.per_device(configs[0].batch, mesh, f"{names[0]}: scorer.batch")
  labels = targets(frames.psi, configs[0].binary)
  members = [_open_member(c, p, name, n) for c, p, name in zip(configs, ckpt_paths, names)]
  for done in sorted({g.epochs_done for g in members if g.epochs_done < g.config.epochs}):
    at = [k for k, g in enumerate(members) if g.epochs_done == done]
    trained = _train_group([members[k] for k in at], frames, labels, vmap, stream_config,
                           progress, on_epoch, mesh)
    for k, g in zip(at, trained):
      members[k] = g
  for g in members:
    if g.config.epochs == 0 and not os.path.exists(g.path):  # keep the initial weights
      if parallel.is_main():
        checkpoint.save(g.path, g.ts._asdict(), _checkpoint_meta(g.config, n, 0, []))
      parallel.barrier(f"{g.name} initial weights")
  members = [g._replace(ts=parallel.to_host(g.ts)) for g in members]
  return [(g.ts.params, g.ts.state, g.history) for g in members]


def fit(config: ScorerConfig, rgb, seg: np.ndarray | None = None,
        psi: np.ndarray | None = None, ckpt_path: str = "", name: str = "scorer",
        progress: bool = True, on_epoch: Callable[[int, float], None] | None = None,
        stream_config: StreamConfig = StreamConfig(), mesh=None
        ) -> tuple[dict, dict, list[float]]:
  """Train Ψθ on frames, checkpointing to ``ckpt_path`` after every epoch and resuming
  from it (an interrupted run continues to the same final weights).

  Each epoch visits a permutation of the frames fixed by (seed, epoch) in batches of
  ``config.batch`` (the remainder is dropped; each batch's indices sorted); step i's
  augmentation key is ``fold_in(key, i)``. The same frames as arrays or from a
  ``FrameStore`` give byte-identical checkpoints.

  Args:
    config: the recipe.
    rgb: [F, H, W_, 3] uint8 frames, or a ``Frames`` source (then no ``seg``, ``psi``).
    seg: [F, H, W_] segmentation ids.
    psi: [F] ψ_t of each frame (``config.binary`` turns them into binary labels).
    ckpt_path: checkpoint file (created, resumed and overwritten atomically).
    name: what progress bars and errors call this scorer.
    progress: show tqdm bars.
    on_epoch: called with (epochs done, mean loss of the epoch) after each checkpoint.
    stream_config: background decoding threads and prefetch depth.
    mesh: the devices the steps run on, data-parallel (default ``parallel.mesh()``).

  Returns:
    (params, state, train loss per epoch), numpy.

  Raises:
    TrainingDiverged: a non-finite loss, reported at its first step (the checkpoint of the
      last good epoch stays).
    CheckpointError: ``ckpt_path`` belongs to another config or other data.
    ParallelError: the batch does not divide over the mesh's devices.
    ValueError: fewer frames than one batch, or inconsistent array shapes.
  """
  frames = _as_frames(rgb, seg, psi, name)
  if not ckpt_path:
    raise ValueError(f"{name}: no checkpoint path")
  callback = None if on_epoch is None else (lambda e, losses: on_epoch(e, losses[0]))
  (out,) = fit_ensemble([config], frames, [ckpt_path], [name], vmap=False,
                        stream_config=stream_config, progress=progress, on_epoch=callback,
                        mesh=mesh)
  return out


def _as_frames(rgb, seg, psi, name: str) -> Frames:
  if seg is None and psi is None and hasattr(rgb, "read"):
    return rgb
  if (seg is None or psi is None or np.ndim(rgb) != 4 or not len(rgb) == len(seg) == len(psi)
      or np.shape(rgb)[1:3] != np.shape(seg)[1:3]):
    raise ValueError(f"{name}: rgb {np.shape(rgb)}, seg {np.shape(seg)} and psi "
                     f"{np.shape(psi)} do not match")
  return stream.ArrayFrames(rgb, seg, np.asarray(psi))
