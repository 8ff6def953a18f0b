import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tsjax.nn import optim


def _rosenbrock(p):
  return (1.0 - p["x"]) ** 2 + 100.0 * (p["y"] - p["x"] ** 2) ** 2


def _minimise(opt, loss, p0, steps):
  def body(_, carry):
    p, s = carry
    updates, s = opt.update(jax.grad(loss)(p), s, p)
    return optim.apply_updates(p, updates), s

  return jax.jit(lambda p: jax.lax.fori_loop(0, steps, body, (p, opt.init(p))))(p0)[0]


@pytest.mark.parametrize("opt, steps", [
    (optim.sgd(1e-3, momentum=0.9), 5000),
    (optim.sgd(1e-3, momentum=0.9, nesterov=True), 5000),
    (optim.adam(0.05), 2000),
    (optim.chain(optim.clip_by_global_norm(10.0),
                 optim.adamw(optim.warmup_cosine(0.05, 100, 3000), weight_decay=0.0)), 3000),
])
def test_converges_on_rosenbrock(opt, steps):
  p = _minimise(opt, _rosenbrock, {"x": jnp.float32(-1.2), "y": jnp.float32(1.0)}, steps)
  np.testing.assert_allclose([p["x"], p["y"]], [1.0, 1.0], atol=2e-3)


def test_adam_first_three_steps_closed_form():
  # f(x) = 0.5 * a * x^2 elementwise, g = a * x. Adam's moments in closed form:
  # m_t = (1-b1) sum_i b1^(t-i) g_i, v_t = (1-b2) sum_i b2^(t-i) g_i^2,
  # x_{t} = x_{t-1} - lr * (m_t / (1-b1^t)) / (sqrt(v_t / (1-b2^t)) + eps).
  a = np.array([1.0, 4.0, -0.5])
  lr, b1, b2, eps = 0.1, 0.9, 0.999, 1e-8
  opt = optim.adam(lr, b1, b2, eps)
  x = jnp.asarray([1.0, -2.0, 3.0], jnp.float32)
  state = opt.init(x)
  want, grads = np.array([1.0, -2.0, 3.0]), []
  for t in range(1, 4):
    grads.append(a * want)
    m = (1 - b1) * sum(b1 ** (t - i) * g for i, g in enumerate(grads, start=1))
    v = (1 - b2) * sum(b2 ** (t - i) * g ** 2 for i, g in enumerate(grads, start=1))
    want = want - lr * (m / (1 - b1 ** t)) / (np.sqrt(v / (1 - b2 ** t)) + eps)
    updates, state = opt.update(jnp.asarray(a, jnp.float32) * x, state, x)
    x = optim.apply_updates(x, updates)
    np.testing.assert_allclose(x, want, rtol=1e-5, err_msg=f"step {t}")
  # Step 1 moves every coordinate by lr against the gradient's sign.
  assert int(state.count) == 3


def _all_optimizers():
  return {
      "sgd": optim.sgd(0.1),
      "momentum": optim.sgd(0.1, momentum=0.9),
      "nesterov": optim.sgd(optim.constant(0.1), momentum=0.9, nesterov=True),
      "adam": optim.adam(1e-3),
      "adamw": optim.adamw(optim.warmup_cosine(1e-3, 2, 10), weight_decay=0.1),
      "chain": optim.chain(optim.clip_by_global_norm(1.0), optim.adam(1e-3)),
  }


def _tree():
  return {"w": jnp.arange(6.0, dtype=jnp.float32).reshape(2, 3),
          "layers": [jnp.ones((2,), jnp.float32), (jnp.full((), 2.0, jnp.float32),)]}


def _loss(p):
  return (jnp.sum(jnp.sin(p["w"]) ** 2) + jnp.sum((p["layers"][0] - 3.0) ** 2)
          + p["layers"][1][0] ** 4)


@pytest.mark.parametrize("name", list(_all_optimizers()))
def test_jitted_step_keeps_state_structure_and_dtypes(name):
  opt = _all_optimizers()[name]
  params = _tree()
  state = opt.init(params)

  @jax.jit
  def step(params, state):
    updates, state = opt.update(jax.grad(_loss)(params), state, params)
    return optim.apply_updates(params, updates), state

  new_params, new_state = step(params, state)
  for before, after in ((params, new_params), (state, new_state)):
    assert jax.tree_util.tree_structure(before) == jax.tree_util.tree_structure(after)
    assert ([jnp.result_type(x) for x in jax.tree_util.tree_leaves(before)]
            == [jnp.result_type(x) for x in jax.tree_util.tree_leaves(after)])
  inner = new_state.inner if isinstance(new_state, optim.ChainState) else ()
  for s in (new_state, *inner):
    assert s.count.dtype == jnp.int32 and int(s.count) == 1
  # jit and no jit agree; a second step runs from the returned state.
  u_eager, s_eager = opt.update(jax.grad(_loss)(params), state, params)
  for a, b in zip(jax.tree_util.tree_leaves((optim.apply_updates(params, u_eager), s_eager)),
                  jax.tree_util.tree_leaves((new_params, new_state))):
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
  step(new_params, new_state)


def _against_torch(torch, topt, xt, opt, a, steps: int, label: str) -> None:
  """``steps`` steps of torch's optimizer on 0.5·Σ a·x² from xt and of ours from the same
  start (gradient a·x) end at the same point."""
  x = jnp.asarray([1.0, -2.0, 3.0])
  state = opt.init(x)
  for _ in range(steps):
    topt.zero_grad()
    (0.5 * torch.from_numpy(a) * xt ** 2).sum().backward()
    topt.step()
    updates, state = opt.update(a * x, state, x)
    x = optim.apply_updates(x, updates)
  np.testing.assert_allclose(x, xt.detach().numpy(), rtol=1e-5, err_msg=label)


def test_sgd_matches_torch():
  torch = pytest.importorskip("torch")
  a = np.array([1.0, 4.0, -0.5], np.float32)
  for momentum, nesterov in ((0.0, False), (0.9, False), (0.9, True)):
    xt = torch.tensor([1.0, -2.0, 3.0], requires_grad=True)
    topt = torch.optim.SGD([xt], lr=0.1, momentum=momentum, nesterov=nesterov)
    opt = optim.sgd(0.1, momentum, nesterov)
    _against_torch(torch, topt, xt, opt, a, 4, f"{momentum} {nesterov}")


def test_adam_and_adamw_match_torch():
  torch = pytest.importorskip("torch")
  a = np.array([1.0, 4.0, -0.5], np.float32)
  for name in ("adam", "adamw"):
    xt = torch.tensor([1.0, -2.0, 3.0], requires_grad=True)
    if name == "adam":
      topt, opt = torch.optim.Adam([xt], lr=0.1), optim.adam(0.1)
    else:
      topt, opt = torch.optim.AdamW([xt], lr=0.1, weight_decay=0.5), optim.adamw(0.1,
                                                                                   weight_decay=0.5)
    _against_torch(torch, topt, xt, opt, a, 5, name)


def test_adamw_decay_is_decoupled():
  # With zero gradients Adam's direction is 0, so AdamW's step is exactly -lr * wd * p.
  opt = optim.adamw(0.1, weight_decay=0.5)
  p = jnp.asarray([2.0, -4.0])
  updates, _ = opt.update(jnp.zeros(2), opt.init(p), p)
  np.testing.assert_allclose(updates, [-0.1, 0.2], rtol=1e-6)
  with pytest.raises(ValueError, match="params"):
    opt.update(jnp.zeros(2), opt.init(p))


def test_clip_by_global_norm():
  clip = optim.clip_by_global_norm(1.0)
  g = {"a": jnp.asarray([3.0]), "b": jnp.asarray([[4.0]])}  # norm 5
  out, state = clip.update(g, clip.init(g))
  np.testing.assert_allclose(out["a"], [0.6], rtol=1e-6)
  np.testing.assert_allclose(out["b"], [[0.8]], rtol=1e-6)
  small = jax.tree_util.tree_map(lambda x: 0.1 * x, g)  # norm 0.5: unchanged
  out, _ = clip.update(small, state)
  np.testing.assert_allclose(out["b"], [[0.4]], rtol=1e-6)
  np.testing.assert_allclose(optim.global_norm(g), 5.0)


def test_schedules():
  assert float(optim.constant(0.3)(jnp.int32(7))) == pytest.approx(0.3)
  sched = optim.warmup_cosine(1.0, warmup_steps=4, total_steps=12, end=0.1)
  lrs = [float(sched(jnp.int32(c))) for c in range(14)]
  np.testing.assert_allclose(lrs[:4], [0.25, 0.5, 0.75, 1.0], rtol=1e-6)
  np.testing.assert_allclose(lrs[4], 1.0, rtol=1e-6)
  np.testing.assert_allclose(lrs[8], 0.1 + 0.9 * 0.5, rtol=1e-6)  # half way: cos = 0
  np.testing.assert_allclose(lrs[12:], [0.1, 0.1], rtol=1e-6)
  assert all(a >= b for a, b in zip(lrs[4:], lrs[5:]))
  with pytest.raises(ValueError, match="warmup"):
    optim.warmup_cosine(1.0, 10, 10)


def test_schedule_is_read_at_the_step_count():
  opt = optim.sgd(lambda count: 0.1 * (count + 1).astype(jnp.float32))
  p = jnp.asarray([0.0])
  state = opt.init(p)
  steps = []
  for _ in range(3):
    updates, state = opt.update(jnp.asarray([1.0]), state, p)
    steps.append(float(updates[0]))
  np.testing.assert_allclose(steps, [-0.1, -0.2, -0.3], rtol=1e-6)
