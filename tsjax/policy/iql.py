"""Implicit Q-learning of the tidying policy (paper §V-A, eqs. 5-7; Kostrikov et al. 2022).

The training state holds the actor pi_rho, the critic Q_phi, its target Q_phi-hat (a Polyak
average) and V_varphi (``IQLState``; the networks are ``tsjax.policy.network``'s, the losses
``tsjax.losses``'). One ``train_step``, in the order of Kostrikov et al.'s reference: V by
expectile regression on the target critic (``update_v``, eq. 5), pi by advantage-weighted
regression with the new V (``update_actor``, eq. 7), Q by TD on the new V(s')
(``update_q``, eq. 6), then a Polyak step of the target. Nothing here is jitted: jit
``train_step`` at the entry point with ``config`` static (``tsjax.policy.train.fit`` does).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from tsjax import losses
from tsjax.config import IQLConfig
from tsjax.nn import optim
from tsjax.policy.data import Batch, SceneBatch, composite
from tsjax.policy.network import (Network, action_map, all_object_maps, init_map_network,
                                  init_value_network, object_features, patch_input, value)
from tsjax.policy.prior import masked_log_softmax
from tsjax.types import Array


class TrainState(NamedTuple):
  """A trained network: its weights and optimiser state."""

  params: dict
  bn: dict
  opt: Any  # optimiser state (optim.AdamState)


class IQLState(NamedTuple):
  """The whole IQL training state."""

  actor: TrainState  # pi_rho: action-map network, logits
  critic: TrainState  # Q_phi: action-map network, Q-values
  target: Network  # Q_phi-hat: Polyak average of the critic (params and BN statistics)
  value: TrainState  # V_varphi: scalar network on the scene image
  step: Array  # [] int32 training steps taken


def init(key: Array, config: IQLConfig) -> IQLState:
  """Fresh networks and optimiser states; the target starts as a copy of the critic.
  Consumes ``key``."""
  k_actor, k_critic, k_value = jax.random.split(key, 3)
  opt = _optimizer(config)
  actor = init_map_network(k_actor, config)
  critic = init_map_network(k_critic, config)
  val = init_value_network(k_value, config)
  ts = lambda net: TrainState(net.params, net.bn, opt.init(net.params))
  return IQLState(actor=ts(actor), critic=ts(critic), target=critic, value=ts(val),
                  step=jnp.zeros([], jnp.int32))


def _optimizer(config: IQLConfig) -> optim.Optimizer:
  if config.schedule == "warmup_cosine":
    lr = optim.warmup_cosine(config.lr, config.warmup, max(config.steps, config.warmup + 1))
  else:
    lr = config.lr
  return optim.adamw(lr, weight_decay=config.weight_decay)


def _at_action(maps: Array, action: Array) -> Array:
  """maps [B, Hg, Wg, R] of the moved object, action [B, 4] -> [B] values at (row, col, bin)."""
  b = jnp.arange(maps.shape[0])
  return maps[b, action[:, 1], action[:, 2], action[:, 3]]


def _moved(batch: Batch) -> tuple[Array, Array]:
  """The moved object's I_{-o} [B, H, W_, 3] and patch [B, p, p, 4]."""
  b = jnp.arange(batch.action.shape[0])
  o = batch.action[:, 0]
  return batch.images[b, o], batch.patches[b, o]


def critic_q(params: dict, bn: dict, batch: Batch, grid, patch_size: int, train: bool,
             dtype: str = "float32"):
  """Q(s, a) at the recorded actions: the map of the moved object only. -> ([B], new bn)."""
  images, patches = _moved(batch)
  new_bn = dict(bn)
  feats, new_bn["patch"] = object_features(params, bn, patch_input(patches, patch_size), train,
                                           dtype)
  maps, new_bn["trunk"] = action_map(params, bn, images, feats, grid, train, dtype)
  return _at_action(maps, batch.action), new_bn


def _apply_grads(ts: TrainState, grads, new_bn, config: IQLConfig) -> TrainState:
  updates, opt = _optimizer(config).update(grads, ts.opt, ts.params)
  return TrainState(optim.apply_updates(ts.params, updates), new_bn, opt)


def update_v(state: IQLState, batch: Batch, q_target: Array, config: IQLConfig):
  """One step on L_V = E[L_2^tau(Q_hat(s, a) - V(s))] (eq. 5).

  Args:
    q_target: [B] Q_hat(s, a) of the target critic (``critic_q`` on ``state.target``).

  Returns:
    (new_state, metrics).
  """
  def loss_fn(params):
    v, new_bn = value(params, state.value.bn, batch.scene, True, config.dtype)
    return jnp.mean(losses.expectile_loss(q_target - v, config.tau)), (new_bn, v)

  (loss, (new_bn, v)), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.value.params)
  new = state._replace(value=_apply_grads(state.value, grads, new_bn, config))
  return new, {"v_loss": loss, "v": jnp.mean(v)}


def update_actor(state: IQLState, batch: Batch, advantage: Array, config: IQLConfig):
  """One step on L_pi = -E[min(exp(beta * (Q_hat - V)), 100) log pi(a|s)] (eq. 7).

  log pi normalises over every action of the real objects. Inference masks the actions
  the patch-shift dynamics refuse and renormalises, which keeps the ranking of the valid
  ones; training does not need that mask (nor its per-state footprint tables, the costliest
  part of caching a state), and keeps the demonstrations it would refuse (an object put
  *on* another: 12-16 % of the moves of our TTU data).

  Args:
    advantage: [B] Q_hat(s, a) - V(s).

  Returns:
    (new_state, metrics).
  """
  w = losses.awr_weights(advantage, 0.0, config.beta)
  b = jnp.arange(batch.action.shape[0])
  a = batch.action

  def loss_fn(params):
    maps, new_bn = all_object_maps(params, state.actor.bn, batch.images,
                                   patch_input(batch.patches, config.patch_size),
                                   config.grid, True, dtype=config.dtype)
    real = jnp.broadcast_to(batch.objects[:, :, None, None, None], maps.shape)
    logp = masked_log_softmax(maps, real)
    lp = logp[b, a[:, 0], a[:, 1], a[:, 2], a[:, 3]]
    return jnp.mean(losses.awr_loss(w, lp)), (new_bn, lp)

  (loss, (new_bn, lp)), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.actor.params)
  new = state._replace(actor=_apply_grads(state.actor, grads, new_bn, config))
  return new, {"actor_loss": loss, "log_prob": jnp.mean(lp), "awr_weight": jnp.mean(w),
               "advantage": jnp.mean(advantage)}


def update_q(state: IQLState, batch: Batch, target: Array, config: IQLConfig):
  """One step on L_Q = E[(r + gamma * V(s') - Q(s, a))^2] (eq. 6).

  Args:
    target: [B] ``losses.td_target`` with the new V(s').

  Returns:
    (new_state, metrics).
  """
  def loss_fn(params):
    q, new_bn = critic_q(params, state.critic.bn, batch, config.grid, config.patch_size, True,
                         config.dtype)
    return jnp.mean(losses.q_loss(q, target)), (new_bn, q)

  (loss, (new_bn, q)), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.critic.params)
  new = state._replace(critic=_apply_grads(state.critic, grads, new_bn, config))
  return new, {"q_loss": loss, "q": jnp.mean(q)}


def train_step(state: IQLState, batch: SceneBatch, config: IQLConfig):
  """Update V, pi, Q in IQL's order on one batch of transitions, then the target critic.

  The batch's images (I_{-o_i} of s, the scene images of s and s') are composited here
  from its compact scenes (``tsjax.policy.data.composite``), so only those travel to the
  device. Targets use batch statistics, as the online networks do in training (running
  statistics are only for inference); they never update any BN state. The target moves
  by one Polyak step towards the new critic: target + target_rate * (critic - target).

  Args:
    state: the training state.
    batch: the transitions of this step (``tsjax.policy.data.gather`` of
      ``data.batch_indices``).
    config: the IQL config (static under jit).

  Returns:
    (new_state, metrics): the losses and means of the three updates, [] each.
  """
  batch = composite(batch, config)
  q_hat, _ = critic_q(state.target.params, state.target.bn, batch, config.grid,
                      config.patch_size, True, config.dtype)
  q_hat = jax.lax.stop_gradient(q_hat)
  state, m_v = update_v(state, batch, q_hat, config)
  v, _ = value(state.value.params, state.value.bn, batch.scene, True, config.dtype)
  v_next, _ = value(state.value.params, state.value.bn, batch.next_scene, True, config.dtype)
  state, m_pi = update_actor(state, batch, q_hat - v, config)
  y = losses.td_target(batch.reward, jax.lax.stop_gradient(v_next), config.gamma, batch.done)
  state, m_q = update_q(state, batch, y, config)
  online = Network(state.critic.params, state.critic.bn)
  state = state._replace(target=losses.polyak(state.target, online, config.target_rate),
                         step=state.step + 1)
  return state, {**m_v, **m_pi, **m_q}
