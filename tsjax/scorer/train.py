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
one device the weights are those of an unsharded step. An ensemble's members train side
by side, each on a lane of the devices (``parallel.lanes``), data-parallel within it. Only
process 0 writes checkpoints (after the weights reach every host, ``parallel.to_host``).
"""

from __future__ import annotations

import dataclasses
import functools
import os
from typing import Any, Callable, NamedTuple, Protocol, Sequence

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


def _batch_reader(frames: Frames, labels: np.ndarray):
  """idx [M, b] -> each member's batch [(rgb [b,H,W_,3], seg [b,H,W_], target [b])], the
  union of their frames decoded once."""

  def read(idx):
    union, inverse = np.unique(idx, return_inverse=True)
    rgb, seg = frames.read(union)
    inverse = inverse.reshape(idx.shape)
    return [(rgb[inv], seg[inv], labels[ids]) for inv, ids in zip(inverse, idx)]

  return read


class _Unit(NamedTuple):
  """Members that step together: several stacked into one ``ensemble_step`` (vmap), or
  one through its own ``train_step``; on one lane of the ensemble's devices."""

  members: tuple[int, ...]  # indices into the group
  mesh: Any  # the lane (``parallel.lanes``)
  stacked: bool


def _units(m: int, vmap: bool, mesh) -> list[_Unit]:
  """Member k on lane k mod L; with ``vmap`` a lane's members step as one stacked unit."""
  lanes = parallel.lanes(mesh, m)
  on = [tuple(range(j, m, len(lanes))) for j in range(len(lanes))]
  if vmap:
    return [_Unit(ks, lane, len(ks) > 1) for ks, lane in zip(on, lanes)]
  return [_Unit((k,), lanes[k % len(lanes)], False) for k in range(m)]


def _putter(units: list[_Unit], batch: int) -> Callable:
  """The members' batches (this process's rows) -> each unit's global arrays on its lane,
  sharded on ``data``: the batch axis of a stacked unit's [M, B, ...] arrays, or of one
  member's [B, ...] ones."""

  def put(per_member):
    out = []
    for u in units:
      if u.stacked:
        tree = tuple(np.stack(a) for a in zip(*(per_member[k] for k in u.members)))
        out.append(parallel.shard_along(u.mesh, tree, 1, batch))
      else:
        out.append(parallel.shard(u.mesh, per_member[u.members[0]], batch))
    return out

  return put


def _train_group(group: list[_Member], frames: Frames, labels: np.ndarray, vmap: bool,
                 stream_config: StreamConfig, progress: bool,
                 on_epoch: Callable[[int, list], None] | None, mesh) -> list[_Member]:
  """Train members that have finished the same epochs to the end, one pass over the
  frames a step feeding all, side by side on the lanes of ``mesh`` (``parallel.lanes``)
  and data-parallel within each; checkpoint each after every epoch (process 0 writes,
  every process waits for it)."""
  from tqdm.auto import tqdm  # pylint: disable=import-outside-toplevel

  config, n, m = group[0].config, len(labels), len(group)
  b, start = config.batch, group[0].epochs_done
  rows = parallel.process_rows(b)  # this process's block of every global batch
  steps_per_epoch = n // b
  lrs = _lr_schedule(config, steps_per_epoch * config.epochs)
  aug = (Augment(config.translate_px, config.brightness, config.color)
         if config.augment else None)
  units = _units(m, vmap, mesh)
  for u in units:
    parallel.per_device(b, u.mesh, f"{group[0].name}: scorer.batch")
  ts = [parallel.replicate(u.mesh, _stack([group[k].ts for k in u.members]) if u.stacked
                           else group[u.members[0]].ts) for u in units]
  keys = [np.stack([np.asarray(group[k].key) for k in u.members]) for u in units]
  histories = [list(g.history) for g in group]
  desc = group[0].name if m == 1 else f"{group[0].name} (+{m - 1})"
  order = [k for u in units for k in u.members]  # member of each loss column
  for epoch in range(start, config.epochs):
    orders = [np.random.default_rng((g.config.seed, epoch)).permutation(n) for g in group]
    idx = [np.stack([np.sort(o[i * b:(i + 1) * b]) for o in orders])[:, rows]
           for i in range(steps_per_epoch)]  # [M, B / processes] per step
    batches = stream.prefetch(_batch_reader(frames, labels), idx, stream_config.workers,
                              stream_config.prefetch, put=_putter(units, b))
    totals, pending = [0.0] * m, []
    bar = tqdm(total=steps_per_epoch, desc=f"{desc} epoch {epoch + 1}/{config.epochs}",
               disable=not progress, leave=False)
    try:
      for i, batch in enumerate(batches):
        step = epoch * steps_per_epoch + i
        values = []
        for j, (u, one) in enumerate(zip(units, batch)):
          if u.stacked:
            ts[j], value = ensemble_step(ts[j], *one, keys[j], np.int32(step), lrs[step],
                                         aug, config.dtype)
          else:
            key = np.asarray(jax.random.fold_in(keys[j][0], step))
            ts[j], value = train_step(ts[j], *one, key, lrs[step], aug, config.dtype)
          values.append(value)
        pending.append(values)
        if len(pending) == config.log_every or i == steps_per_epoch - 1:
          # [S, M] in ``order``: the host syncs here only
          host = np.stack([np.concatenate([np.reshape(v, (-1,)) for v in row])
                           for row in parallel.to_host(pending)])
          values = np.empty_like(host)
          values[:, order] = host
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
    members = _members(units, parallel.to_host(ts), m)  # every process takes part
    for k, g in enumerate(group):
      histories[k].append(totals[k] / steps_per_epoch)
      if parallel.is_main():
        checkpoint.save(g.path, members[k]._asdict(),
                        _checkpoint_meta(g.config, n, epoch + 1, histories[k]))
    parallel.barrier(f"{group[0].name} epoch {epoch + 1}")  # the checkpoints are written
    start = epoch + 1
    if on_epoch is not None:
      on_epoch(epoch + 1, [h[-1] for h in histories])
  members = _members(units, parallel.to_host(ts), m)
  return [g._replace(ts=t, epochs_done=config.epochs, history=h)
          for g, t, h in zip(group, members, histories)]


def _members(units: list[_Unit], states: list, m: int) -> list:
  """The units' (host) states -> each member's TrainState, in member order."""
  out = [None] * m
  for u, t in zip(units, states):
    for k, one in zip(u.members, _unstack(t, len(u.members)) if u.stacked else [t]):
      out[k] = one
  return out


def fit_ensemble(configs: Sequence[ScorerConfig], frames: Frames, ckpt_paths: Sequence[str],
                 names: Sequence[str] | None = None, vmap: bool = True,
                 stream_config: StreamConfig = StreamConfig(), progress: bool = True,
                 on_epoch: Callable[[int, list], None] | None = None, mesh=None
                 ) -> list[tuple[dict, dict, list[float]]]:
  """Train M scorers of one recipe (``configs`` differ only by their seed) on the same
  frames together: each step decodes the union of the members' batches once and steps
  all of them, member k visiting exactly the batches ``fit`` would give it alone.

  Members resume from their checkpoints; a finished one is only loaded, and members that
  have finished different numbers of epochs train in groups of equal progress. The
  members spread over the lanes of ``mesh`` (``parallel.lanes``: member k on lane k mod L,
  data-parallel within it), whose steps the host dispatches without waiting, so the lanes
  run side by side. With ``vmap`` the members of a lane step as one jitted
  ``ensemble_step`` (equal to training alone up to float rounding: XLA computes the vmapped
  convolutions as grouped ones); without, each member's own ``train_step`` runs, giving
  bitwise the weights of ``fit`` alone on one device (a lane of one device each).

  Args:
    configs: the members' recipes.
    frames: the training frames (``Frames``).
    ckpt_paths: each member's checkpoint file (created, resumed, overwritten atomically).
    names: what progress bars and errors call each member (default scorer, scorer_1, ...).
    vmap: step the members of each lane as one vmapped step.
    stream_config: background decoding threads and prefetch depth.
    progress: show tqdm bars.
    on_epoch: called with (epochs done, [mean loss of the epoch] per member of the group)
      after each epoch's checkpoints.
    mesh: the devices the members spread over (default ``parallel.ensemble_mesh()``:
      every device of every process, split CPU devices included).

  Returns:
    [(params, state, train loss per epoch)] per member, numpy on every process.

  Raises:
    TrainingDiverged: a non-finite loss, reported at its first step (the checkpoints of
      the last good epoch stay).
    CheckpointError: a checkpoint belongs to another config or other data.
    ParallelError: the batch does not divide over a lane's devices.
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
  mesh = parallel.ensemble_mesh() if mesh is None else mesh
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
                        mesh=parallel.mesh() if mesh is None else mesh)
  return out


def _as_frames(rgb, seg, psi, name: str) -> Frames:
  if seg is None and psi is None and hasattr(rgb, "read"):
    return rgb
  if (seg is None or psi is None or np.ndim(rgb) != 4 or not len(rgb) == len(seg) == len(psi)
      or np.shape(rgb)[1:3] != np.shape(seg)[1:3]):
    raise ValueError(f"{name}: rgb {np.shape(rgb)}, seg {np.shape(seg)} and psi "
                     f"{np.shape(psi)} do not match")
  return stream.ArrayFrames(rgb, seg, np.asarray(psi))
