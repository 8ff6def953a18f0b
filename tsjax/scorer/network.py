"""The tidiness scorer's input and network: background removal, ImageNet normalisation,
augmentation, the ResNet-18 score, the loss of Eq. 3 and the score functions the planner
calls (single networks and ensembles)."""

from __future__ import annotations

import functools
from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from tsjax.config import ScorerConfig
from tsjax.nn import optim, preprocess, resnet

Array = jax.Array


class TrainingDiverged(RuntimeError):
  """The loss became NaN or infinite; the last good checkpoint is kept."""

  def __init__(self, name: str, step: int, epoch: int, kept: int):
    self.step, self.epoch = step, epoch
    kept_msg = f"kept the checkpoint after epoch {kept}" if kept else "no checkpoint kept"
    super().__init__(f"{name}: loss is not finite at step {step} (epoch {epoch + 1}); "
                     f"training stopped, {kept_msg}")


class TrainState(NamedTuple):
  params: dict  # ResNet-18 weights
  state: dict  # BatchNorm running statistics
  opt: optim.AdamState  # Adam moments and step count


class Augment(NamedTuple):
  """Layout-preserving augmentation (static: ``translate_px`` sets padding shapes)."""

  translate_px: int  # shift by U{-t..t} pixels along each axis (zeros come in)
  brightness: float  # whole image times U(1 - b, 1 + b)
  color: float  # each channel times U(1 - c, 1 + c)


# ------------------------------------------------------------------------------ the input


def object_mask(seg: Array) -> Array:
  """[..., H, W_] segmentation ids -> bool mask of object pixels (id >= 1; the table is 0,
  nothing is -1)."""
  return seg > 0


def _normalise(rgb01: Array, mask: Array) -> Array:
  return preprocess.normalise(jnp.where(mask[..., None], rgb01, 0.0))


def prepare(rgb: Array, object_mask: Array) -> Array:
  """The scorer's input: background removed, then ImageNet-normalised.

  Args:
    rgb: [..., H, W_, 3] uint8 (0-255) or float (0-1), e.g. an image read from disk or a
      ``dynamics.composite`` of a planning state.
    object_mask: [..., H, W_] bool, True on object pixels (``object_mask(seg)``, or a mask
      read from disk).

  Returns:
    [..., H, W_, 3] float32; pixels outside the mask are 0 before normalisation.
  """
  rgb = jnp.asarray(rgb)
  if rgb.shape[-1] != 3 or jnp.shape(object_mask) != rgb.shape[:-1]:
    raise ValueError(f"prepare: need rgb [...,H,W,3] and mask [...,H,W], got "
                     f"{rgb.shape} and {jnp.shape(object_mask)}")
  return _normalise(preprocess.to_unit(rgb), jnp.asarray(object_mask, bool))


def augment(key: Array, rgb01: Array, mask: Array, aug: Augment) -> tuple[Array, Array]:
  """Jitter a batch without changing what its layouts mean: per-image brightness and
  colour gains, and one small translation shared by the batch (a dynamic slice; no flips:
  left and right matter on a table). Consumes ``key``.

  Args:
    key: PRNG key.
    rgb01: [B, H, W_, 3] float32 in [0, 1].
    mask: [B, H, W_] bool object masks (moved with the images).
    aug: the augmentation's ranges.

  Returns:
    (rgb01 [B, H, W_, 3], mask [B, H, W_]).
  """
  if rgb01.ndim != 4 or mask.shape != rgb01.shape[:3]:
    raise ValueError(f"augment: need rgb [B,H,W,3] and mask [B,H,W], got {rgb01.shape}, "
                     f"{mask.shape}")
  b, h, w = mask.shape
  k_b, k_c, k_t = jax.random.split(key, 3)
  gain = jax.random.uniform(k_b, (b, 1, 1, 1), minval=1 - aug.brightness,
                            maxval=1 + aug.brightness)
  gain = gain * jax.random.uniform(k_c, (b, 1, 1, 3), minval=1 - aug.color,
                                   maxval=1 + aug.color)
  rgb01 = jnp.clip(rgb01 * gain, 0.0, 1.0)
  t = aug.translate_px
  if t > 0:
    off = jax.random.randint(k_t, (2,), 0, 2 * t + 1)
    pad = ((0, 0), (t, t), (t, t))
    rgb01 = jax.lax.dynamic_slice(jnp.pad(rgb01, pad + ((0, 0),)), (0, off[0], off[1], 0),
                                  (b, h, w, 3))
    mask = jax.lax.dynamic_slice(jnp.pad(mask, pad), (0, off[0], off[1]), (b, h, w))
  return rgb01, mask


# ---------------------------------------------------------------------------- the network


def network_config(config: ScorerConfig) -> resnet.ResNetConfig:
  return resnet.ResNetConfig(in_channels=3, num_outputs=1, width=config.width)


def init(key: Array, config: ScorerConfig) -> tuple[dict, dict]:
  """Fresh (params, state) of Ψθ. Consumes ``key``."""
  return resnet.init(key, network_config(config))


def score(params: dict, state: dict, x: Array, dtype: str = "float32") -> Array:
  """Ψθ(s) = sigmoid(ResNet-18(x)) with eval-mode BN: x [B, H, W_, 3] (``prepare``d) -> [B]
  float32; the network computes in ``dtype`` (``ScorerConfig.dtype``, static), the head
  and the sigmoid in float32."""
  out, _ = resnet.apply(params, state, x, train=False, dtype=dtype)
  return jax.nn.sigmoid(out[:, 0])


def loss(params: dict, state: dict, x: Array, target: Array,
         dtype: str = "float32") -> tuple[Array, dict]:
  """Eq. 3, L(θ) = E[(Ψθ(s_t) - ψ_t)²], with train-mode BN.

  Args:
    params, state: the network (float32).
    x: [B, H, W_, 3] prepared images.
    target: [B] labels (ψ_t, or the binary labels).
    dtype: the network's compute dtype (static); the sigmoid and the error are float32.

  Returns:
    (mean squared error [] float32, new BN state float32).
  """
  out, new_state = resnet.apply(params, state, x, train=True, dtype=dtype)
  return jnp.mean(jnp.square(jax.nn.sigmoid(out[:, 0]) - target)), new_state


def targets(psi: np.ndarray, binary: bool) -> np.ndarray:
  """Training labels from ψ_t: ψ itself, or 1 on the tidy frame (ψ = 1) and 0 elsewhere."""
  psi = np.asarray(psi, np.float32)
  return (psi >= 1.0 - 1e-6).astype(np.float32) if binary else psi


def frame_index(psi: np.ndarray, num_frames: int) -> np.ndarray:
  """t in 1..T of each frame from ψ_t = (t - 1) / (T - 1)."""
  return np.rint(np.asarray(psi) * (num_frames - 1)).astype(np.int64) + 1


def optimizer(lr: float | Array = 1e-4) -> optim.Optimizer:
  """The published optimizer, Adam (torch defaults); the state does not depend on ``lr``."""
  return optim.adam(lr)


@functools.partial(jax.jit, static_argnames=("aug", "dtype"))
def train_step(ts: TrainState, rgb: Array, seg: Array, target: Array, key: Array,
               lr: Array, aug: Augment | None, dtype: str = "float32"
               ) -> tuple[TrainState, Array]:
  """One Adam step on eq. 3 for a batch; jitted (``aug`` and ``dtype`` static, ``lr``
  traced). Gradients, Adam moments, parameters and BN statistics are float32 whatever the
  compute ``dtype``.

  Args:
    ts: params, BN state and Adam state.
    rgb: [B, H, W_, 3] uint8.
    seg: [B, H, W_] int segmentation ids.
    target: [B] float32 labels.
    key: PRNG key for the augmentation (consumed).
    lr: [] learning rate of this step.
    aug: augmentation ranges, or None for none.
    dtype: the network's compute dtype (``ScorerConfig.dtype``).

  Returns:
    (new TrainState, loss []).
  """
  rgb01, mask = preprocess.to_unit(rgb), object_mask(seg)
  if aug is not None:
    rgb01, mask = augment(key, rgb01, mask, aug)
  x = _normalise(rgb01, mask)
  (value, new_state), grads = jax.value_and_grad(loss, has_aux=True)(ts.params, ts.state, x,
                                                                       target, dtype)
  updates, opt = optimizer(lr).update(grads, ts.opt, ts.params)
  return TrainState(optim.apply_updates(ts.params, updates), new_state, opt), value


@functools.partial(jax.jit, static_argnames="dtype")
def _predict_batch(params: dict, state: dict, rgb: Array, seg: Array, dtype: str) -> Array:
  return score(params, state, prepare(rgb, object_mask(seg)), dtype)


def make_score_fn(params: dict, state: dict, dtype: str = "float32"
                  ) -> Callable[[Array, Array], Array]:
  """``score_fn(rgb [B,H,W,3], mask [B,H,W]) -> [B]`` for the search (not jitted here), the
  network computing in ``dtype`` (the scorer's ``ScorerConfig.dtype``)."""
  return lambda rgb, mask: score(params, state, prepare(rgb, mask), dtype)


def pessimistic(scores: Array, pessimism: float) -> Array:
  """[M, B] member scores -> [B]: their mean less ``pessimism`` times their (population)
  standard deviation. With two members and pessimism 1 that is the lower of the two."""
  return jnp.mean(scores, 0) - pessimism * jnp.std(scores, 0)


def make_ensemble_score_fn(members: Sequence[tuple[dict, dict]], pessimism: float = 0.0,
                           dtype: str = "float32") -> Callable[[Array, Array], Array]:
  """The Ψθ of scorers trained alike with different seeds: ``score_fn`` of
  ``make_score_fn``'s signature over ``members`` = [(params, state)], their mean, or with
  ``pessimism`` κ > 0 their mean less κ standard deviations (``pessimistic``); every member
  computes in ``dtype`` (their recipe's ``ScorerConfig.dtype``).

  A search maximises its scorer, and so seeks out the states one network over-rates; the
  members' errors are partly independent, so their mean is harder to fool (one member is
  ``make_score_fn`` itself), and a state they disagree on is worth less still with κ > 0.
  The input is preprocessed once for all members.
  """
  if not members:
    raise ValueError("make_ensemble_score_fn: no members")
  if pessimism < 0:
    raise ValueError(f"make_ensemble_score_fn: pessimism must be >= 0, got {pessimism}")
  if len(members) == 1:
    return make_score_fn(*members[0], dtype)

  def score_fn(rgb, mask):
    x = prepare(rgb, mask)
    return pessimistic(jnp.stack([score(p, s, x, dtype) for p, s in members]), pessimism)

  return score_fn
