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
