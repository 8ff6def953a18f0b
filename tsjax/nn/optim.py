"""Handwritten optimizers as ``Optimizer(init, update)`` pairs over any pytree (optax-style).

``update(grads, state, params) -> (updates, new_state)`` and ``apply_updates(params,
updates) = params + updates``: sgd / adam / adamw return the final step (already scaled by
``-lr``); clip_by_global_norm transforms gradients and goes first in a ``chain``. Every state
is a NamedTuple with an int32 ``count`` (steps taken), and keeps its structure and dtypes
across a jitted step. ``lr`` is a float or a schedule ``count -> lr`` evaluated at the
number of steps already taken (0 on the first step).
"""

from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

Array = jax.Array
Schedule = Callable[[Array], Array]
tree_map = jax.tree_util.tree_map


class Optimizer(NamedTuple):
  init: Callable[[Any], Any]  # params -> state
  update: Callable[..., tuple[Any, Any]]  # (grads, state, params=None) -> (updates, state)


class SgdState(NamedTuple):
  count: Array  # [] int32
  trace: Any  # momentum buffer like params (None without momentum)


class AdamState(NamedTuple):
  count: Array  # [] int32
  mu: Any  # first moment, like params
  nu: Any  # second moment, like params


class ClipState(NamedTuple):
  count: Array  # [] int32


class ChainState(NamedTuple):
  count: Array  # [] int32
  inner: tuple  # the chained optimizers' states, in order


# -------------------------------------------------------------------------------- schedules


def constant(value: float) -> Schedule:
  """The schedule ``count -> value``."""
  return lambda count: jnp.asarray(value, jnp.float32)


def warmup_cosine(peak: float, warmup_steps: int, total_steps: int,
                  end: float = 0.0) -> Schedule:
  """Linear warm-up to ``peak`` then cosine decay to ``end`` at ``total_steps``.

  lr(c) = peak * (c + 1) / warmup_steps for c < warmup_steps (so the first step is not
  wasted and step ``warmup_steps - 1`` is at peak), then
  end + (peak - end) * (1 + cos(pi * (c - warmup_steps) / (total_steps - warmup_steps))) / 2,
  and ``end`` from ``total_steps`` on.
  """
  if not 0 <= warmup_steps < total_steps:
    raise ValueError(f"warmup_cosine: need 0 <= warmup_steps < total_steps, got "
                     f"{warmup_steps}, {total_steps}")

  def schedule(count):
    c = jnp.asarray(count, jnp.float32)
    warm = peak * (c + 1.0) / max(warmup_steps, 1)
    frac = jnp.clip((c - warmup_steps) / (total_steps - warmup_steps), 0.0, 1.0)
    cos = end + (peak - end) * 0.5 * (1.0 + jnp.cos(math.pi * frac))
    return jnp.where(c < warmup_steps, warm, cos).astype(jnp.float32)

  return schedule


def _schedule(lr: float | Schedule) -> Schedule:
  return lr if callable(lr) else constant(lr)


def _count0() -> Array:
  return jnp.zeros([], jnp.int32)


# ------------------------------------------------------------------------------- optimizers


def sgd(lr: float | Schedule, momentum: float = 0.0, nesterov: bool = False) -> Optimizer:
  """torch.optim.SGD (dampening 0): b = momentum * b + g; step = -lr * (g + momentum * b if
  nesterov else b); without momentum step = -lr * g."""
  if nesterov and momentum <= 0.0:
    raise ValueError("sgd: nesterov needs momentum > 0")
  lr_fn = _schedule(lr)

  def init(params):
    trace = tree_map(jnp.zeros_like, params) if momentum > 0.0 else None
    return SgdState(_count0(), trace)

  def update(grads, state, params=None):
    del params
    lr_t = lr_fn(state.count)
    if momentum > 0.0:
      trace = tree_map(lambda b, g: momentum * b + g, state.trace, grads)
      direction = (tree_map(lambda b, g: g + momentum * b, trace, grads) if nesterov
                   else trace)
    else:
      trace, direction = None, grads
    updates = tree_map(lambda d: (-lr_t * d).astype(d.dtype), direction)
    return updates, SgdState(state.count + 1, trace)

  return Optimizer(init, update)


def _adam_direction(grads, state: AdamState, b1: float, b2: float, eps: float):
  """Torch's Adam direction m_hat / (sqrt(v_hat) + eps) and the new moments."""
  t = (state.count + 1).astype(jnp.float32)
  mu = tree_map(lambda m, g: b1 * m + (1.0 - b1) * g, state.mu, grads)
  nu = tree_map(lambda v, g: b2 * v + (1.0 - b2) * jnp.square(g), state.nu, grads)
  c1, c2 = 1.0 - b1 ** t, 1.0 - b2 ** t
  direction = tree_map(lambda m, v: (m / c1) / (jnp.sqrt(v / c2) + eps), mu, nu)
  return direction, AdamState(state.count + 1, mu, nu)


def _adam_init(params) -> AdamState:
  return AdamState(_count0(), tree_map(jnp.zeros_like, params), tree_map(jnp.zeros_like, params))


def adam(lr: float | Schedule, b1: float = 0.9, b2: float = 0.999,
         eps: float = 1e-8) -> Optimizer:
  """torch.optim.Adam (Kingma & Ba 2015, eps outside the square root)."""
  lr_fn = _schedule(lr)

  def update(grads, state, params=None):
    del params
    lr_t = lr_fn(state.count)
    direction, new_state = _adam_direction(grads, state, b1, b2, eps)
    return tree_map(lambda d: (-lr_t * d).astype(d.dtype), direction), new_state

  return Optimizer(_adam_init, update)


def adamw(lr: float | Schedule, b1: float = 0.9, b2: float = 0.999, eps: float = 1e-8,
          weight_decay: float = 1e-2) -> Optimizer:
  """torch.optim.AdamW (Loshchilov & Hutter 2019): step = -lr * (adam_dir + wd * params)."""
  lr_fn = _schedule(lr)

  def update(grads, state, params=None):
    if params is None:
      raise ValueError("adamw: update needs params for the decoupled weight decay")
    lr_t = lr_fn(state.count)
    direction, new_state = _adam_direction(grads, state, b1, b2, eps)
    updates = tree_map(lambda d, p: (-lr_t * (d + weight_decay * p)).astype(p.dtype),
                       direction, params)
    return updates, new_state

  return Optimizer(_adam_init, update)


def global_norm(tree) -> Array:
  """sqrt of the sum of squares of every leaf."""
  return jnp.sqrt(sum(jnp.sum(jnp.square(x)) for x in jax.tree_util.tree_leaves(tree)))


def clip_by_global_norm(max_norm: float) -> Optimizer:
  """Scale gradients by max_norm / ||g|| when their global norm exceeds ``max_norm``."""

  def update(grads, state, params=None):
    del params
    norm = global_norm(grads)
    scale = jnp.where(norm > max_norm, max_norm / jnp.maximum(norm, 1e-30), 1.0)
    return (tree_map(lambda g: (g * scale).astype(g.dtype), grads),
            ClipState(state.count + 1))

  return Optimizer(lambda params: ClipState(_count0()), update)


def chain(*opts: Optimizer) -> Optimizer:
  """Apply ``opts`` in order, each to the previous one's output."""

  def init(params):
    return ChainState(_count0(), tuple(o.init(params) for o in opts))

  def update(grads, state, params=None):
    inner = []
    for o, s in zip(opts, state.inner):
      grads, s = o.update(grads, s, params)
      inner.append(s)
    return grads, ChainState(state.count + 1, tuple(inner))

  return Optimizer(init, update)


def apply_updates(params, updates):
  """params + updates, leaf by leaf, keeping each parameter's dtype."""
  return tree_map(lambda p, u: (p + u).astype(p.dtype), params, updates)
