"""The implicit Q-learning losses (Kostrikov et al. 2022; paper §V-A, eqs. 5-7) on arrays.

Losses are plain arithmetic on arrays of any (matching) shape and are returned unreduced,
one value per element, so callers choose how to average and what to mask. None of them
touches a network: ``tsjax.policy.iql`` evaluates the networks and feeds these functions.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

Array = jax.Array

AWR_CLIP = 100.0  # the published cap on the advantage weight exp(beta * (Q - V))


def expectile_loss(u: Array, tau: float | Array) -> Array:
  """The asymmetric squared loss L_2^tau(u) = |tau - 1(u < 0)| * u^2 (paper eq. 5).

  With u = Q_target(s, a) - V(s), minimising its mean over the data makes V the
  tau-expectile of Q under the behaviour policy: tau = 0.5 is the mean, tau -> 1 the max.

  Args:
    u: [...] residuals Q - V.
    tau: the expectile in [0, 1] (0.7 in the paper); traced, so it can be swept.

  Returns:
    [...] per-element losses.
  """
  weight = jnp.where(u < 0, 1.0 - tau, tau)
  return weight * jnp.square(u)


def td_target(r: Array, v_next: Array, gamma: float | Array, done: Array) -> Array:
  """The one-step target y = r + gamma * (1 - done) * V(s') of paper eq. 6.

  No bootstrap past a terminal transition: when s' is the tidy frame (done) the target is r.

  Args:
    r: [...] rewards.
    v_next: [...] V(s'); the caller stops its gradient.
    gamma: discount (0.9 in the paper).
    done: [...] bool or {0, 1}, s' is terminal.

  Returns:
    [...] targets.
  """
  return r + gamma * jnp.where(done, 0.0, v_next)


def q_loss(q: Array, target: Array) -> Array:
  """The TD loss (r + gamma * V(s') - Q(s, a))^2 of paper eq. 6, given y = ``td_target``.

  Args:
    q: [...] Q(s, a) of the online critic.
    target: [...] y from ``td_target`` (gradient stopped here).

  Returns:
    [...] per-element squared errors.
  """
  return jnp.square(jax.lax.stop_gradient(target) - q)


def awr_weights(q: Array, v: Array, beta: float | Array, clip: float = AWR_CLIP) -> Array:
  """Advantage weights min(exp(beta * (Q_target(s, a) - V(s))), clip) of paper eq. 7.

  Args:
    q: [...] Q_target(s, a) of the lagged critic.
    v: [...] V(s).
    beta: inverse temperature (3 in the paper).
    clip: upper bound on a weight (100, as published).

  Returns:
    [...] non-negative weights, gradient stopped.
  """
  w = jnp.minimum(jnp.exp(beta * (q - v)), clip)
  return jax.lax.stop_gradient(w)


def awr_loss(weights: Array, log_prob: Array) -> Array:
  """The advantage-weighted regression loss -w * log pi(a|s) (the negated eq. 7).

  Args:
    weights: [...] from ``awr_weights`` (1 everywhere is behaviour cloning).
    log_prob: [...] log pi(a | s) of the demonstrated actions.

  Returns:
    [...] per-element losses.
  """
  return -jax.lax.stop_gradient(weights) * log_prob


def polyak(target, online, rate: float | Array):
  """Soft target update target <- (1 - rate) * target + rate * online, leaf by leaf.

  Args:
    target, online: pytrees of the same structure (the lagged and the live critic).
    rate: the step towards ``online`` (0.005 in IQL); 1 copies ``online``.

  Returns:
    The new target pytree, each leaf in its own dtype.
  """
  return jax.tree_util.tree_map(
      lambda t, o: ((1.0 - rate) * t + rate * o).astype(t.dtype), target, online)
