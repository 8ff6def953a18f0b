import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from tsjax.nn import layers


# Jitted once per shape: eager im2col would compile each of its kh*kw slices separately.
_conv = jax.jit(layers.conv2d, static_argnums=(2, 3), static_argnames="im2col")


def _rand(seed, *shape, dtype=np.float32):
  return np.random.default_rng(seed).standard_normal(shape).astype(dtype)


CONV_CASES = [  # (H, W_, Cin, Cout, k, stride, padding)
    (7, 9, 3, 4, 3, 1, 1),
    (8, 8, 2, 5, 3, 2, 1),
    (9, 6, 3, 2, 7, 2, 3),
    (6, 7, 4, 3, 1, 2, 0),
    (5, 8, 2, 3, 3, 2, "SAME"),
    (5, 5, 2, 3, 3, 1, "VALID"),
    (2, 2, 4, 4, 3, 1, 1),
    (4, 3, 4, 4, 3, 2, 1),
]


@pytest.mark.parametrize("case", CONV_CASES)
def test_conv_paths_agree(case):
  h, w_, cin, cout, k, stride, padding = case
  x, w = _rand(0, 2, h, w_, cin), _rand(1, k, k, cin, cout)
  direct = _conv(w, x, stride, padding, im2col=False)
  im2col = _conv(w, x, stride, padding, im2col=True)
  assert direct.shape == im2col.shape
  np.testing.assert_allclose(im2col, direct, rtol=1e-5, atol=1e-5)


def test_conv_picks_im2col_on_small_maps():
  w = jnp.ones((3, 3, 8, 8))
  small = jax.make_jaxpr(lambda x: layers.conv2d(w, x, 1, 1))(jnp.ones((1, 2, 5, 8)))
  strided = jax.make_jaxpr(lambda x: layers.conv2d(w, x, 2, 1))(jnp.ones((1, 4, 4, 8)))
  large = jax.make_jaxpr(lambda x: layers.conv2d(w, x, 1, 1))(jnp.ones((1, 3, 5, 8)))
  assert "conv_general_dilated" not in str(small)
  assert "conv_general_dilated" not in str(strided)  # output 2x2
  assert "conv_general_dilated" in str(large)


def test_conv_takes_im2col_only_on_cpu():
  """A 2x5 map is tiny: im2col on CPU, lax's convolution on a GPU or TPU; a 3x5 map takes
  lax's convolution everywhere. ``backend=None`` decides for ``jax.default_backend()``."""
  w = jnp.ones((3, 3, 8, 8))
  trace = lambda h, **kw: str(jax.make_jaxpr(lambda x: layers.conv2d(w, x, 1, 1, **kw))(
      jnp.ones((1, h, 5, 8))))
  assert layers.use_im2col((1, 2, 5, 8), (2, 5), "cpu")
  assert "conv_general_dilated" not in trace(2, backend="cpu")
  for backend in ("gpu", "tpu"):
    assert not layers.use_im2col((1, 2, 5, 8), (2, 5), backend)
    assert "conv_general_dilated" in trace(2, backend=backend)
  assert not layers.use_im2col((1, 3, 5, 8), (3, 5), "cpu")
  assert "conv_general_dilated" in trace(3, backend="cpu")
  assert ("conv_general_dilated" in trace(2)) == (jax.default_backend() not in ("cpu",))
  assert "conv_general_dilated" not in trace(2, backend="gpu", im2col=True)  # forced


@pytest.mark.parametrize("im2col", [False, True])
def test_conv_and_dense_compute_in_the_input_dtype(im2col):
  """bf16 inputs give bf16 outputs within bf16 rounding of the float32 result (8 bits of
  mantissa: a relative error ~2^-8 per operand; over a 27-term sum, well under 3 %)."""
  x, w = _rand(20, 2, 5, 6, 3), _rand(21, 3, 3, 3, 4)
  want = _conv(w, x, 1, 1, im2col=im2col)
  got = _conv(w, jnp.asarray(x, jnp.bfloat16), 1, 1, im2col=im2col)
  assert got.dtype == jnp.bfloat16
  scale = float(jnp.max(jnp.abs(want)))
  np.testing.assert_allclose(np.asarray(got, np.float32), want, atol=0.03 * scale)
  p = {"w": _rand(22, 6, 5), "b": _rand(23, 5)}
  xd = _rand(24, 3, 6)
  got_d = layers.dense(p, jnp.asarray(xd, jnp.bfloat16))
  assert got_d.dtype == jnp.bfloat16
  np.testing.assert_allclose(np.asarray(got_d, np.float32), layers.dense(p, xd),
                             atol=0.03 * float(jnp.max(jnp.abs(layers.dense(p, xd)))))


def test_batch_norm_of_bfloat16_keeps_float32_statistics():
  """The statistics of a bf16 input are those of its values in float32, exactly; the
  running statistics stay float32 and the output is bf16."""
  x = jnp.asarray(3.0 * _rand(25, 4, 3, 5, 6) + 1.0, jnp.bfloat16)
  p = {"scale": _rand(26, 6), "bias": _rand(27, 6)}
  s = {"mean": _rand(28, 6), "var": 0.5 + np.abs(_rand(29, 6))}
  for train in (True, False):
    y, new_s = layers.batch_norm(p, s, x, train)
    y32, s32 = layers.batch_norm(p, s, x.astype(jnp.float32), train)
    assert y.dtype == jnp.bfloat16
    assert all(v.dtype == jnp.float32 for v in jax.tree_util.tree_leaves(new_s))
    for k in ("mean", "var"):
      np.testing.assert_array_equal(new_s[k], s32[k])
    np.testing.assert_array_equal(y, y32.astype(jnp.bfloat16))


def test_float32_layers_trace_no_cast():
  """On float32 inputs no cast is traced: ``cast`` is the identity, and the layers' float32
  programs hold no convert to another dtype."""
  w, x = jnp.ones((3, 3, 4, 4)), jnp.ones((2, 6, 6, 4))
  assert layers.cast(x, jnp.float32) is x
  p, s = layers.batch_norm_init(4)
  for f in (lambda x: layers.conv2d(w, x, 1, 1, im2col=False),
            lambda x: layers.conv2d(w, x, 1, 1, im2col=True),
            lambda x: layers.dense({"w": w[0, 0], "b": w[0, 0, 0]}, x),
            lambda x: layers.batch_norm(p, s, x, True),
            lambda x: layers.max_pool(layers.relu(x))):
    jaxpr = str(jax.make_jaxpr(f)(x))
    assert "bf16" not in jaxpr and "new_dtype=bfloat16" not in jaxpr


def test_conv_rejects_mismatched_channels():
  with pytest.raises(ValueError, match="Cin"):
    layers.conv2d(jnp.ones((3, 3, 4, 2)), jnp.ones((1, 5, 5, 3)))


@pytest.mark.parametrize("im2col", [False, True])
def test_conv_gradients_finite_difference(im2col):
  with jax.enable_x64(True):
    x, w = _rand(2, 2, 5, 4, 3, dtype=np.float64), _rand(3, 3, 3, 3, 2, dtype=np.float64)
    f = lambda w, x: jnp.sum(jnp.sin(layers.conv2d(w, x, 2, 1, im2col=im2col)))
    check_grads(f, (w, x), order=1, modes=("rev",), eps=1e-5, atol=1e-6, rtol=1e-6)


def test_dense_gradients_finite_difference():
  with jax.enable_x64(True):
    p = {"w": _rand(4, 5, 3, dtype=np.float64), "b": _rand(5, 3, dtype=np.float64)}
    x = _rand(6, 4, 5, dtype=np.float64)
    f = lambda p, x: jnp.sum(jnp.tanh(layers.dense(p, x)))
    check_grads(f, (p, x), order=1, modes=("rev",), eps=1e-5, atol=1e-6, rtol=1e-6)


@pytest.mark.parametrize("train", [True, False])
def test_batch_norm_gradients_finite_difference(train):
  with jax.enable_x64(True):
    p = {"scale": _rand(7, 3, dtype=np.float64), "bias": _rand(8, 3, dtype=np.float64)}
    s = {"mean": _rand(9, 3, dtype=np.float64), "var": 1.0 + np.arange(3.0)}
    x = _rand(10, 2, 3, 4, 3, dtype=np.float64)
    weights = _rand(11, 2, 3, 4, 3, dtype=np.float64)  # a non-symmetric loss
    f = lambda p, x: jnp.sum(weights * layers.batch_norm(p, s, x, train)[0] ** 2)
    check_grads(f, (p, x), order=1, modes=("rev",), eps=1e-5, atol=1e-5, rtol=1e-5)


def test_batch_norm_running_stats_by_hand():
  # Channel 0 holds 1, 2, 3, 4 (mean 2.5, biased var 1.25, unbiased var 5/3); channel 1 is 0.
  x = np.zeros((2, 1, 2, 2), np.float32)
  x[..., 0] = np.array([1.0, 2.0, 3.0, 4.0]).reshape(2, 1, 2)
  p = {"scale": np.array([2.0, 1.0], np.float32), "bias": np.array([0.5, 0.0], np.float32)}
  s = {"mean": np.array([1.0, 1.0], np.float32), "var": np.array([2.0, 2.0], np.float32)}
  y, new_s = layers.batch_norm(p, s, x, train=True)
  np.testing.assert_allclose(new_s["mean"], [0.9 * 1 + 0.1 * 2.5, 0.9 * 1], rtol=1e-6)
  np.testing.assert_allclose(new_s["var"], [0.9 * 2 + 0.1 * 5 / 3, 0.9 * 2], rtol=1e-6)
  want = 2.0 * (np.array([1, 2, 3, 4]) - 2.5) / np.sqrt(1.25 + 1e-5) + 0.5
  np.testing.assert_allclose(np.asarray(y[..., 0]).reshape(-1), want, rtol=1e-5)
  np.testing.assert_allclose(y[..., 1], 0.0)
  y_eval, s_eval = layers.batch_norm(p, s, x, train=False)
  assert s_eval is s
  np.testing.assert_allclose(y_eval[..., 1], (0 - 1.0) / np.sqrt(2.0 + 1e-5), rtol=1e-6)


def test_max_pool_pads_with_minus_infinity():
  x = -1.0 - np.arange(16, dtype=np.float32).reshape(1, 4, 4, 1)  # all negative
  y = layers.max_pool(x, 3, 2, 1)
  # Windows (rows/cols -1..1, 1..3) of -1 - (4r + c): the max is at the smallest r, c inside.
  np.testing.assert_array_equal(y[0, :, :, 0], [[-1.0, -2.0], [-5.0, -6.0]])


POOL_CASES = [((2, 7, 9, 3), 3, 2, 1), ((2, 8, 8, 3), 2, 2, 0), ((2, 9, 11, 3), 3, 1, 1),
              ((2, 10, 12, 4), 3, 2, "SAME")]


@pytest.mark.parametrize("case", POOL_CASES)
@pytest.mark.parametrize("jit", [False, True])
def test_max_pool_gradient_is_reduce_windows_bit_for_bit(case, jit):
  """The same map and the same gradient bits as lax's pooling, ties included: on small
  integers most windows hold several maxima (the first in row-major order takes the
  gradient), and with stride 1 an input sums up to nine windows' gradients."""
  shape, window, stride, padding = case
  rng = np.random.default_rng(0)
  for x in (rng.integers(0, 3, shape).astype(np.float32),
            np.maximum(_rand(1, *shape), 0.0)):
    y, back = jax.vjp(lambda x: layers.max_pool(x, window, stride, padding), x)
    y_lax, back_lax = jax.vjp(
        lambda x: layers.max_pool_autodiff(x, window, stride, padding), x)
    g = _rand(2, *y.shape)
    grad = jax.jit(back) if jit else back
    np.testing.assert_array_equal(y, y_lax)
    np.testing.assert_array_equal(grad(g)[0], back_lax(g)[0])


def test_max_pool_gradient_survives_a_fused_producer():
  """conv -> batch norm -> ReLU -> pool in one jit: XLA may recompute the producer in
  another fusion, to other last bits; the first maxima are found with the pooled values
  themselves, so the jitted gradient is the eager one up to rounding (found by comparing
  recomputed inputs with the pooled map, a third of it went missing)."""
  w, x = _rand(0, 7, 7, 3, 8) * 0.1, np.random.default_rng(1).random((4, 32, 40, 3), np.float32)
  p, s = layers.batch_norm_init(8)
  weight = _rand(2, 4, 8, 10, 8)

  def f(w, p):
    y, _ = layers.batch_norm(p, s, layers.conv2d(w, x, 2, 3), True)
    return jnp.sum(layers.max_pool(layers.relu(y)) * weight)

  eager, jitted = jax.grad(f, (0, 1))(w, p), jax.jit(jax.grad(f, (0, 1)))(w, p)
  for a, b in zip(jax.tree_util.tree_leaves(eager), jax.tree_util.tree_leaves(jitted)):
    np.testing.assert_allclose(b, a, rtol=1e-4, atol=1e-4 * float(np.max(np.abs(a))))


def test_max_pool_gradient_finite_difference():
  with jax.enable_x64(True):
    x = _rand(3, 2, 7, 9, 3, dtype=np.float64)  # distinct values: no ties
    check_grads(lambda x: jnp.sum(jnp.sin(layers.max_pool(x))), (x,), order=1,
                modes=("rev",), eps=1e-6, atol=1e-6, rtol=1e-6)


def test_global_avg_pool_and_relu():
  x = np.arange(24, dtype=np.float32).reshape(2, 3, 2, 2) - 10.0
  np.testing.assert_allclose(layers.global_avg_pool(x), x.mean(axis=(1, 2)))
  np.testing.assert_array_equal(layers.relu(x), np.maximum(x, 0.0))


def test_initialisers_match_torchvision_statistics():
  w = layers.conv_init(jax.random.PRNGKey(0), 3, 3, 64, 128)
  assert w.shape == (3, 3, 64, 128) and w.dtype == jnp.float32
  np.testing.assert_allclose(np.std(w), np.sqrt(2.0 / (9 * 128)), rtol=0.02)
  d = layers.dense_init(jax.random.PRNGKey(1), 400, 300)
  bound = 1.0 / 20.0
  for a in (d["w"], d["b"]):
    assert float(jnp.max(jnp.abs(a))) <= bound
    assert float(jnp.max(jnp.abs(a))) > 0.9 * bound
  assert d["w"].shape == (400, 300) and d["b"].shape == (300,)
  p, s = layers.batch_norm_init(5)
  np.testing.assert_array_equal(p["scale"], 1.0)
  np.testing.assert_array_equal(p["bias"], 0.0)
  np.testing.assert_array_equal(s["var"], 1.0)


# --------------------------------------------------------------------- torch cross-checks


@pytest.mark.parametrize("case", [c for c in CONV_CASES if isinstance(c[-1], int)])
def test_conv_matches_torch(case):
  torch = pytest.importorskip("torch")
  h, w_, cin, cout, k, stride, padding = case
  x, w = _rand(12, 2, h, w_, cin), _rand(13, k, k, cin, cout)
  want = torch.nn.functional.conv2d(torch.from_numpy(x.transpose(0, 3, 1, 2)),
                                    torch.from_numpy(w.transpose(3, 2, 0, 1)),
                                    stride=stride, padding=padding)
  for im2col in (False, True):
    got = _conv(w, x, stride, padding, im2col=im2col)
    np.testing.assert_allclose(got, want.numpy().transpose(0, 2, 3, 1), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("train", [True, False])
def test_batch_norm_matches_torch(train):
  torch = pytest.importorskip("torch")
  F = torch.nn.functional
  x = 3.0 * _rand(14, 4, 3, 5, 6) + 1.0
  p = {"scale": _rand(15, 6), "bias": _rand(16, 6)}
  s = {"mean": _rand(17, 6), "var": 0.5 + np.abs(_rand(18, 6))}
  rm, rv = torch.from_numpy(s["mean"].copy()), torch.from_numpy(s["var"].copy())
  want = F.batch_norm(torch.from_numpy(x.transpose(0, 3, 1, 2)), rm, rv,
                      torch.from_numpy(p["scale"]), torch.from_numpy(p["bias"]),
                      training=train, momentum=0.1, eps=1e-5)
  y, new_s = layers.batch_norm(p, s, x, train)
  np.testing.assert_allclose(y, want.numpy().transpose(0, 2, 3, 1), rtol=1e-4, atol=1e-5)
  np.testing.assert_allclose(new_s["mean"], rm.numpy(), rtol=1e-5, atol=1e-6)
  np.testing.assert_allclose(new_s["var"], rv.numpy(), rtol=1e-5, atol=1e-6)


def test_max_pool_matches_torch():
  torch = pytest.importorskip("torch")
  x = _rand(19, 2, 9, 8, 3)
  want = torch.nn.functional.max_pool2d(torch.from_numpy(x.transpose(0, 3, 1, 2)), 3, 2, 1)
  np.testing.assert_array_equal(layers.max_pool(x), want.numpy().transpose(0, 2, 3, 1))
