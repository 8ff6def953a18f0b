"""Training the tidiness scorer: the jitted step, the learning-rate schedule, resumable
``fit`` with its checkpoints, and ``load``."""

from __future__ import annotations

import math
import os
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import config as config_lib
from tsjax.config import ScorerConfig
from tsjax.nn import checkpoint, optim

from tsjax.scorer.network import (Augment, TrainingDiverged, TrainState, init, optimizer,
                                  targets, train_step)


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


def _saved_recipe(meta) -> dict | None:
  """A checkpoint's scorer config in ``to_dict``'s form, a field it lacks at its default
  (None if it holds none, or one ``ScorerConfig`` refuses)."""
  try:
    return config_lib.to_dict(config_lib.from_dict(meta["scorer"], ScorerConfig))
  except (KeyError, TypeError, config_lib.ConfigError):
    return None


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
  return (_saved_recipe(meta) == config_lib.to_dict(config)
          and meta.get("epochs_done") == config.epochs)


def fit(config: ScorerConfig, rgb: np.ndarray, seg: np.ndarray, psi: np.ndarray,
        ckpt_path: str, name: str = "scorer", progress: bool = True,
        on_epoch: Callable[[int, float], None] | None = None
        ) -> tuple[dict, dict, list[float]]:
  """Train Ψθ on frames, checkpointing to ``ckpt_path`` after every epoch and resuming
  from it (an interrupted run continues to the same final weights).

  Each epoch visits a permutation of the frames fixed by (seed, epoch) in batches of
  ``config.batch`` (the remainder is dropped); step i's augmentation key is
  ``fold_in(key, i)``.

  Args:
    config: the recipe.
    rgb: [F, H, W_, 3] uint8 frames.
    seg: [F, H, W_] segmentation ids.
    psi: [F] ψ_t of each frame (``config.binary`` turns them into binary labels).
    ckpt_path: checkpoint file (created, resumed and overwritten atomically).
    name: what progress bars and errors call this scorer.
    progress: show tqdm bars.
    on_epoch: called with (epochs done, mean loss of the epoch) after each checkpoint.

  Returns:
    (params, state, train loss per epoch).

  Raises:
    TrainingDiverged: a non-finite loss (the checkpoint of the last good epoch stays).
    CheckpointError: ``ckpt_path`` belongs to another config or other data.
    ValueError: fewer frames than one batch, or inconsistent array shapes.
  """
  from tqdm.auto import tqdm

  n = len(psi)
  if len(rgb) != n or len(seg) != n or rgb.shape[1:3] != seg.shape[1:3]:
    raise ValueError(f"{name}: rgb {rgb.shape}, seg {seg.shape} and psi {np.shape(psi)} "
                     "do not match")
  if tuple(rgb.shape[1:3]) != tuple(config.size):
    raise ValueError(f"{name}: frames are {rgb.shape[1:3]}, the config wants {config.size}")
  if n < config.batch:
    raise ValueError(f"{name}: {n} frames are fewer than one batch of {config.batch}")
  labels = targets(psi, config.binary)
  steps_per_epoch = n // config.batch
  lrs = _lr_schedule(config, steps_per_epoch * config.epochs)
  k_init, k_aug = jax.random.split(jax.random.PRNGKey(config.seed))
  aug = (Augment(config.translate_px, config.brightness, config.color)
         if config.augment else None)

  params, state = init(k_init, config)
  ts = TrainState(params, state, optimizer().init(params))
  epochs_done, history = 0, []
  if os.path.exists(ckpt_path):
    tree, meta = checkpoint.load(ckpt_path, like=ts._asdict())
    if _saved_recipe(meta) != config_lib.to_dict(config) or meta.get("frames") != n:
      raise checkpoint.CheckpointError(
          f"checkpoint {ckpt_path}: made by another {name} config or other data; "
          "choose another run folder")
    ts = TrainState(**jax.tree_util.tree_map(jnp.asarray, tree))
    epochs_done, history = int(meta["epochs_done"]), list(meta["train_loss"])

  for epoch in range(epochs_done, config.epochs):
    order = np.random.default_rng((config.seed, epoch)).permutation(n)
    total, bar = 0.0, tqdm(range(steps_per_epoch), desc=f"{name} epoch {epoch + 1}/"
                           f"{config.epochs}", disable=not progress, leave=False)
    for i in bar:
      step = epoch * steps_per_epoch + i
      idx = np.sort(order[i * config.batch:(i + 1) * config.batch])
      ts, value = train_step(ts, rgb[idx], seg[idx], labels[idx],
                             jax.random.fold_in(k_aug, step), lrs[step], aug, config.dtype)
      value = float(value)
      if not math.isfinite(value):
        raise TrainingDiverged(name, step, epoch, epochs_done)
      total += value
      bar.set_postfix(loss=f"{value:.4f}", refresh=False)
    bar.close()
    history.append(total / steps_per_epoch)
    epochs_done = epoch + 1
    checkpoint.save(ckpt_path, ts._asdict(),
                    _checkpoint_meta(config, n, epochs_done, history))
    if on_epoch is not None:
      on_epoch(epochs_done, history[-1])
  if epochs_done == 0:  # zero epochs: keep the initial weights as the checkpoint
    checkpoint.save(ckpt_path, ts._asdict(), _checkpoint_meta(config, n, 0, history))
  return ts.params, ts.state, history
