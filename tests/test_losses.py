import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tsjax import losses
from tsjax.nn import optim


U = np.array([-2.0, -0.5, 0.0, 0.5, 2.0], np.float32)
# |tau - 1(u < 0)| * u^2 with u^2 = [4, .25, 0, .25, 4]: negative u weigh 1 - tau, the rest tau.
EXPECTILE_TABLE = {
    0.0: [4.0, 0.25, 0.0, 0.0, 0.0],
    0.5: [2.0, 0.125, 0.0, 0.125, 2.0],
    0.7: [1.2, 0.075, 0.0, 0.175, 2.8],
    1.0: [0.0, 0.0, 0.0, 0.25, 4.0],
}


@pytest.mark.parametrize("jit", [False, True])
@pytest.mark.parametrize("tau", sorted(EXPECTILE_TABLE))
def test_expectile_loss_hand_table(tau, jit):
  fn = jax.jit(losses.expectile_loss) if jit else losses.expectile_loss
  np.testing.assert_allclose(fn(jnp.asarray(U), tau), EXPECTILE_TABLE[tau], rtol=1e-6)


def test_expectile_minimiser_is_the_expectile():
  # For values {0, 1} with P(1) = p the tau-expectile is tau p / (tau p + (1 - tau)(1 - p)).
  q = jnp.asarray([1.0] * 6 + [0.0] * 4)  # p = 0.6
  vs = jnp.linspace(0.0, 1.0, 10001)
  risk = jax.vmap(lambda v: jnp.mean(losses.expectile_loss(q - v, 0.7)))(vs)
  expected = 0.7 * 0.6 / (0.7 * 0.6 + 0.3 * 0.4)
  assert abs(float(vs[jnp.argmin(risk)]) - expected) < 1e-3


def test_awr_weights_and_clip():
  q = jnp.asarray([0.0, 1.0, -1.0, 2.0, 50.0])
  w = losses.awr_weights(q, 0.0, 3.0)
  # exp(3 * adv): 1, e^3, e^-3, e^6 = 403 -> 100, e^150 -> 100 (clipped, no inf).
  np.testing.assert_allclose(w, [1.0, np.exp(3.0), np.exp(-3.0), 100.0, 100.0], rtol=1e-5)
  assert float(losses.awr_weights(jnp.asarray(1.0), 0.0, 3.0, clip=10.0)) == 10.0
  g = jax.grad(lambda q: jnp.sum(losses.awr_weights(q, 0.0, 3.0)))(q)
  np.testing.assert_array_equal(g, 0.0)  # weights are constants for the actor


def test_awr_loss_is_weighted_negative_log_likelihood():
  w = jnp.asarray([1.0, 2.0, 0.5])
  lp = jnp.asarray([-1.0, -0.5, -3.0])
  np.testing.assert_allclose(losses.awr_loss(w, lp), [1.0, 1.0, 1.5])
  g = jax.grad(lambda lp: jnp.sum(losses.awr_loss(w, lp)))(lp)
  np.testing.assert_allclose(g, -w)


def test_td_target_with_and_without_done():
  r = jnp.asarray([0.0, 1.0, 0.0, 1.0])
  v_next = jnp.asarray([0.5, 0.8, 2.0, 3.0])
  done = jnp.asarray([False, True, False, True])
  # 0 + .9 * .5, 1 (terminal), 0 + .9 * 2, 1 (terminal).
  np.testing.assert_allclose(losses.td_target(r, v_next, 0.9, done), [0.45, 1.0, 1.8, 1.0],
                             rtol=1e-6)
  np.testing.assert_allclose(losses.td_target(r, v_next, 0.9, done.astype(jnp.float32)),
                             [0.45, 1.0, 1.8, 1.0], rtol=1e-6)


def test_q_loss_gradient_only_through_q():
  q, y = jnp.asarray([0.2, 1.0]), jnp.asarray([0.5, 0.0])
  np.testing.assert_allclose(losses.q_loss(q, y), [0.09, 1.0], rtol=1e-6)
  gq, gy = jax.grad(lambda q, y: jnp.sum(losses.q_loss(q, y)), (0, 1))(q, y)
  np.testing.assert_allclose(gq, 2 * (q - y))
  np.testing.assert_array_equal(gy, 0.0)


def test_polyak_arithmetic():
  target = {"w": jnp.ones((2,)), "b": [jnp.zeros((), jnp.float32)]}
  online = {"w": jnp.full((2,), 3.0), "b": [jnp.asarray(10.0)]}
  new = losses.polyak(target, online, 0.25)
  np.testing.assert_allclose(new["w"], [1.5, 1.5])  # 0.75 * 1 + 0.25 * 3
  np.testing.assert_allclose(new["b"][0], 2.5)
  assert new["w"].dtype == jnp.float32
  copy = losses.polyak(target, online, 1.0)
  np.testing.assert_array_equal(copy["w"], online["w"])
  # n steps of rate a towards a fixed online value close the gap by (1 - a)^n.
  t = jnp.asarray(0.0)
  for _ in range(100):
    t = losses.polyak(t, jnp.asarray(1.0), 0.005)
  np.testing.assert_allclose(t, 1.0 - 0.995 ** 100, rtol=1e-5)


# --- a tiny offline problem: IQL must beat behaviour cloning on the same data ---------------

S, A = 5, 3  # chain states; actions: 0 advance (reward 1 on reaching the goal), 1 stay,
#              2 knock the table over (terminal, reward 0)
GAMMA, TAU, BETA = 0.9, 0.7, 3.0  # the published IQL values (tsjax.config.IQLConfig)


def _env(s, a):
  s2 = np.where(a == 0, s + 1, s)
  goal = s2 == S
  return np.minimum(s2, S - 1), goal.astype(np.float32), goal | (a == 2)


def _dataset():
  """Per state 40 transitions: 20 optimal (advance) and 20 of a uniformly random behaviour."""
  rng = np.random.default_rng(0)
  s = np.repeat(np.arange(S), 40)
  a = np.where(np.tile(np.arange(40) < 20, S), 0, rng.integers(0, A, S * 40))
  s2, r, done = _env(s, a)
  return tuple(jnp.asarray(x) for x in (s, a, r, s2, done))


def _train(weighted: bool, steps: int = 1000):
  """Tabular Q, V, pi in the update order of ``tsjax.policy.iql.train_step`` (V, pi, Q, target)."""
  s, a, r, s2, done = _dataset()
  rows = jnp.arange(a.shape[0])
  params = {"q": jnp.zeros((S, A)), "v": jnp.zeros((S,)), "pi": jnp.zeros((S, A))}
  opt = optim.adam(0.05)

  def step(carry, _):
    params, target, opt_state = carry
    q_hat = target[s, a]
    g_v = jax.grad(lambda p: jnp.mean(losses.expectile_loss(q_hat - p["v"][s], TAU)))(params)
    upd, opt_state = opt.update(g_v, opt_state, params)
    params = optim.apply_updates(params, upd)
    w = losses.awr_weights(q_hat, params["v"][s], BETA) if weighted else jnp.ones_like(q_hat)
    y = losses.td_target(r, params["v"][s2], GAMMA, done)

    def loss(p):
      lp = jax.nn.log_softmax(p["pi"][s])[rows, a]
      return jnp.mean(losses.awr_loss(w, lp)) + jnp.mean(losses.q_loss(p["q"][s, a], y))

    upd, opt_state = opt.update(jax.grad(loss)(params), opt_state, params)
    params = optim.apply_updates(params, upd)
    return (params, losses.polyak(target, params["q"], 0.05), opt_state), None

  init = (params, params["q"], opt.init(params))
  (params, _, _), _ = jax.lax.scan(step, init, None, steps)
  return params


def _policy_value(pi: np.ndarray) -> np.ndarray:
  """Exact V^pi of the chain: solve (I - gamma P_pi) V = r_pi."""
  p = np.zeros((S, S))
  r = np.zeros(S)
  for s in range(S):
    for a in range(A):
      s2, rew, done = _env(np.asarray(s), np.asarray(a))
      r[s] += pi[s, a] * rew
      if not done:
        p[s, s2] += pi[s, a]
  return np.linalg.solve(np.eye(S) - GAMMA * p, r)


def test_iql_beats_behaviour_cloning_on_noisy_demonstrations():
  iql = _train(weighted=True)
  bc = _train(weighted=False)
  pi_iql = np.asarray(jax.nn.softmax(iql["pi"]))
  pi_bc = np.asarray(jax.nn.softmax(bc["pi"]))
  # BC copies the data: P(advance) = the fraction of advances in each state's data.
  _, a, _, _, _ = _dataset()
  np.testing.assert_allclose(pi_bc[:, 0], np.asarray(a == 0).reshape(S, 40).mean(1),
                             atol=0.02)
  # IQL's Q knows the trap is worth 0 and advancing the most; V sits between them.
  q = np.asarray(iql["q"])
  assert np.all(q[:, 0] > q[:, 1]) and np.all(q[:, 1] > q[:, 2] + 0.2)
  assert abs(q[-1, 0] - 1.0) < 0.02  # the last advance is terminal: Q = r = 1
  assert np.all(pi_iql[:, 0] > pi_bc[:, 0] + 0.05)
  assert np.all(pi_iql[:, 2] < 0.5 * pi_bc[:, 2])
  v_iql, v_bc = _policy_value(pi_iql), _policy_value(pi_bc)
  assert v_iql.mean() > v_bc.mean() + 0.2  # measured 0.70 vs 0.35
  assert np.all(v_iql > v_bc)
