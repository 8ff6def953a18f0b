"""Pure-function layers over NHWC arrays, and torchvision-matching initialisers.

Every layer is a plain function of its parameters and inputs; parameters are dicts of arrays:
conv weights are a bare array ``[kh, kw, Cin, Cout]`` (HWIO), batch norm has
``p = {"scale", "bias"}`` (trainable) and ``s = {"mean", "var"}`` (running statistics),
dense has ``p = {"w" [Din, Dout], "b" [Dout]}``.

Parameters are float32; a layer computes in the dtype of its input ``x`` (float32 or
bfloat16), casting its weights to it, except that batch norm's statistics and normalisation
are at least float32 whatever ``x`` is. On float32 inputs no cast is traced at all.

Shapes use B batch, H x W_ feature map, C channels.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

Array = jax.Array
Padding = str | int

# XLA's CPU convolution is ~30-50x slower than a plain matmul when the feature map is tiny
# (e.g. a 3x3 conv on the 2x2 stage-4 map of a 64x64 input): on CPU, at or below this many
# pixels in height or width, conv2d lowers to im2col + matmul instead. Above it lax wins or
# ties; on a GPU or TPU lax's convolution is used at every size.
IM2COL_MAX_SIDE = 2
IM2COL_BACKENDS = ("cpu",)  # backends whose tiny-map convolutions take the im2col path


def cast(x: Array, dtype) -> Array:
  """``x`` in ``dtype``; ``x`` itself (no convert traced) when it already has it."""
  return x if x.dtype == dtype else x.astype(dtype)


def use_im2col(x_shape, out_hw: tuple[int, int], backend: str) -> bool:
  """Whether ``conv2d`` takes the im2col path by default: on a backend of
  ``IM2COL_BACKENDS`` when the input [B, H, W_, C] or output map is at most
  ``IM2COL_MAX_SIDE`` pixels high or wide."""
  return (backend in IM2COL_BACKENDS
          and min(*out_hw, x_shape[1], x_shape[2]) <= IM2COL_MAX_SIDE)


def _pads(size: int, k: int, stride: int, padding: Padding) -> tuple[int, int]:
  """(low, high) padding of one spatial axis; "SAME" follows lax (extra pixel at the end)."""
  if isinstance(padding, int):
    return padding, padding
  if padding == "VALID":
    return 0, 0
  if padding == "SAME":
    out = -(-size // stride)
    total = max((out - 1) * stride + k - size, 0)
    return total // 2, total - total // 2
  raise ValueError(f"padding must be 'SAME', 'VALID' or an int, got {padding!r}")


def _im2col_conv(w: Array, x: Array, stride: int, pads) -> Array:
  """The same convolution as ``lax.conv_general_dilated`` as patch extraction + one matmul."""
  kh, kw, cin, cout = w.shape
  b, h, w_, _ = x.shape
  (pt, pb), (pl, pr) = pads
  xp = jnp.pad(x, ((0, 0), (pt, pb), (pl, pr), (0, 0)))
  ho = (h + pt + pb - kh) // stride + 1
  wo = (w_ + pl + pr - kw) // stride + 1
  cols = [
      lax.slice(xp, (0, i, j, 0), (b, i + stride * (ho - 1) + 1, j + stride * (wo - 1) + 1,
                                   cin), (1, stride, stride, 1))
      for i in range(kh) for j in range(kw)
  ]
  patches = jnp.concatenate(cols, axis=-1)  # [B, Ho, Wo, kh*kw*Cin], (i, j, c) row-major
  return (patches.reshape(b * ho * wo, kh * kw * cin) @ w.reshape(kh * kw * cin, cout)
          ).reshape(b, ho, wo, cout)


def conv2d(w: Array, x: Array, stride: int = 1, padding: Padding = "SAME",
           im2col: bool | None = None, backend: str | None = None) -> Array:
  """2-D cross-correlation (torch's Conv2d without bias or groups), in ``x``'s dtype.

  Args:
    w: [kh, kw, Cin, Cout] weights (HWIO), cast to ``x``'s dtype.
    x: [B, H, W_, Cin] input, float32 or bfloat16.
    stride: the same stride along both axes.
    padding: "SAME", "VALID" or an int p (p zeros on every side, like torch's padding=p).
    im2col: force (True) or forbid (False) the im2col + matmul path; None picks it by
      ``use_im2col``: on CPU, when the input or output map is at most ``IM2COL_MAX_SIDE``
      pixels high or wide.
    backend: the platform ``im2col=None`` decides for ("cpu", "gpu", "tpu"); None:
      ``jax.default_backend()`` when traced.

  Returns:
    [B, Ho, Wo, Cout] in ``x``'s dtype, Ho = (H + pad_h - kh) // stride + 1 (likewise Wo).
  """
  if x.ndim != 4 or w.ndim != 4 or w.shape[2] != x.shape[3]:
    raise ValueError(f"conv2d: need w [kh,kw,Cin,Cout] and x [B,H,W,Cin] with matching Cin, "
                     f"got w {w.shape} and x {x.shape}")
  kh, kw = w.shape[:2]
  pads = (_pads(x.shape[1], kh, stride, padding), _pads(x.shape[2], kw, stride, padding))
  ho = (x.shape[1] + sum(pads[0]) - kh) // stride + 1
  wo = (x.shape[2] + sum(pads[1]) - kw) // stride + 1
  if im2col is None:
    im2col = use_im2col(x.shape, (ho, wo), backend or jax.default_backend())
  w = cast(w, x.dtype)
  if im2col:
    return _im2col_conv(w, x, stride, pads)
  return lax.conv_general_dilated(x, w, (stride, stride), pads,
                                  dimension_numbers=("NHWC", "HWIO", "NHWC"))


def batch_norm(p: dict, s: dict, x: Array, train: bool, momentum: float = 0.1,
               eps: float = 1e-5) -> tuple[Array, dict]:
  """Batch normalisation over (B, H, W_) per channel, with torch's running statistics.

  Train mode normalises with the batch mean and *biased* variance and returns running stats
  ``(1 - momentum) * s + momentum * batch`` where the variance term is the *unbiased* batch
  variance (times n / (n - 1), n = B*H*W_), exactly as ``torch.nn.BatchNorm2d``. Eval mode
  normalises with ``s`` and returns it unchanged. The statistics and
  ``y = (x - mean) * scale / sqrt(var + eps) + bias`` are at least float32 whatever ``x``'s
  dtype (a bfloat16 ``x`` is normalised in float32); ``y`` comes back in ``x``'s dtype.

  Args:
    p: {"scale" [C], "bias" [C]} float32.
    s: {"mean" [C], "var" [C]} float32 running statistics.
    x: [B, H, W_, C] float32 or bfloat16 (any rank >= 2 works: statistics are over every
      axis but the last).
    train: batch statistics (True) or running statistics (False); a Python bool.

  Returns:
    (y [same shape and dtype as x], new_s float32).
  """
  x32 = cast(x, jnp.promote_types(x.dtype, jnp.float32))  # bf16 -> f32; f32, f64 kept
  if train:
    axes = tuple(range(x.ndim - 1))
    mean = jnp.mean(x32, axis=axes)
    var = jnp.mean(jnp.square(x32 - mean), axis=axes)
    n = math.prod(x.shape[:-1])
    unbiased = var * (n / max(n - 1, 1))
    new_s = {"mean": (1.0 - momentum) * s["mean"] + momentum * lax.stop_gradient(mean),
             "var": (1.0 - momentum) * s["var"] + momentum * lax.stop_gradient(unbiased)}
  else:
    mean, var, new_s = s["mean"], s["var"], s
  y = (x32 - mean) * (p["scale"] * lax.rsqrt(var + eps)) + p["bias"]
  return cast(y, x.dtype), new_s


def dense(p: dict, x: Array) -> Array:
  """Affine map ``x @ w + b`` in ``x``'s dtype: p = {"w" [Din, Dout], "b" [Dout]},
  x [..., Din] -> [..., Dout]."""
  return x @ cast(p["w"], x.dtype) + cast(p["b"], x.dtype)


def relu(x: Array) -> Array:
  return jnp.maximum(x, 0.0)


def _pool_pads(x_shape, window: int, stride: int, padding: Padding):
  return (_pads(x_shape[1], window, stride, padding), _pads(x_shape[2], window, stride, padding))


def _window_view(xp: Array, i: int, j: int, stride: int, ho: int, wo: int) -> Array:
  """[B, Ho, Wo, C]: the element at offset (i, j) of every pooling window of ``xp``."""
  b, _, _, c = xp.shape
  return lax.slice(xp, (0, i, j, 0), (b, i + stride * (ho - 1) + 1, j + stride * (wo - 1) + 1,
                                      c), (1, stride, stride, 1))


def max_pool_autodiff(x: Array, window: int = 3, stride: int = 2,
                      padding: Padding = 1) -> Array:
  """``max_pool`` as ``lax.reduce_window`` alone, differentiated by JAX's own rules (the
  reference of its tests and of ``experiments.bench``'s ``nn.pool_grad_speedup``)."""
  return lax.reduce_window(x, -jnp.inf, lax.max, (1, window, window, 1),
                           (1, stride, stride, 1),
                           ((0, 0), *_pool_pads(x.shape, window, stride, padding), (0, 0)))


@functools.partial(jax.custom_vjp, nondiff_argnums=(1, 2, 3))
def max_pool(x: Array, window: int = 3, stride: int = 2, padding: Padding = 1) -> Array:
  """Max pooling of [B, H, W_, C] with -inf padding (torch's MaxPool2d(3, 2, 1) by default).

  Differentiated, the gradient goes to the first maximum of each window in row-major
  order and each input sums its windows' gradients in their row-major order, as
  ``jax.grad`` of ``lax.reduce_window`` does (the same bits where XLA fuses the two alike),
  as ``window²`` strided selects and pads instead of the argmax and scatter XLA makes of
  that gradient, which its CPU backend runs several times slower (``experiments.bench``:
  ``nn.pool_grad_speedup``, the quick scorer's whole training step).
  """
  return max_pool_autodiff(x, window, stride, padding)


def _max_pool_fwd(x, window, stride, padding):
  """The pooled map and, per window, the offset i * window + j of its first maximum in
  row-major order, found in one pass over the same values (a maximum recomputed in another
  fusion could differ in its last bit and match no element)."""
  (pt, pb), (pl, pr) = _pool_pads(x.shape, window, stride, padding)
  xp = jnp.pad(x, ((0, 0), (pt, pb), (pl, pr), (0, 0)), constant_values=-jnp.inf)
  ho = (xp.shape[1] - window) // stride + 1
  wo = (xp.shape[2] - window) // stride + 1
  y = _window_view(xp, 0, 0, stride, ho, wo)
  first = jnp.zeros(y.shape, jnp.int8)
  for k in range(1, window * window):
    v = _window_view(xp, k // window, k % window, stride, ho, wo)
    first = jnp.where(v > y, jnp.int8(k), first)
    y = lax.max(y, v)
  return y, (first, x.shape)


def _max_pool_bwd(window, stride, padding, res, g):
  first, x_shape = res
  (pt, pb), (pl, pr) = _pool_pads(x_shape, window, stride, padding)
  hp, wp = x_shape[1] + pt + pb, x_shape[2] + pl + pr
  ho, wo = g.shape[1:3]
  zero = jnp.zeros((), g.dtype)
  dxp = jnp.zeros((x_shape[0], hp, wp, x_shape[3]), g.dtype)
  for k in reversed(range(window * window)):  # row-major windows reach an input at falling k
    i, j = divmod(k, window)
    dxp = dxp + lax.pad(jnp.where(first == k, g, zero), zero, (
        (0, 0, 0), (i, hp - i - stride * (ho - 1) - 1, stride - 1),
        (j, wp - j - stride * (wo - 1) - 1, stride - 1), (0, 0, 0)))
  return (dxp[:, pt:pt + x_shape[1], pl:pl + x_shape[2]],)


max_pool.defvjp(_max_pool_fwd, _max_pool_bwd)


def global_avg_pool(x: Array) -> Array:
  """[B, H, W_, C] -> [B, C], the mean over the spatial axes."""
  return jnp.mean(x, axis=(1, 2))


# ----------------------------------------------------------------------------- initialisers
# Each initialiser draws one flat vector and slices it: on CPU every distinct shape handed to
# jax.random costs a kernel compile of seconds, which would dominate a ResNet's init.

def conv_inits(key: Array, shapes) -> list[Array]:
  """Kaiming normal, fan_out mode, ReLU gain (torchvision ResNet), N(0, 2 / (kh*kw*Cout)),
  for several conv weights ``shapes`` = [(kh, kw, Cin, Cout), ...] from one draw."""
  sizes = [math.prod(s) for s in shapes]
  flat = jax.random.normal(key, (sum(sizes),), jnp.float32)
  pieces = jnp.split(flat, np.cumsum(sizes)[:-1]) if len(sizes) > 1 else [flat]
  return [math.sqrt(2.0 / (s[0] * s[1] * s[3])) * piece.reshape(s)
          for s, piece in zip(shapes, pieces)]


def conv_init(key: Array, kh: int, kw: int, cin: int, cout: int) -> Array:
  """One Kaiming-normal (fan_out, ReLU) conv weight [kh, kw, Cin, Cout]."""
  return conv_inits(key, [(kh, kw, cin, cout)])[0]


def dense_init(key: Array, din: int, dout: int) -> dict:
  """torch.nn.Linear's default: weight and bias ~ U(-1/sqrt(Din), 1/sqrt(Din))."""
  bound = 1.0 / math.sqrt(din)
  flat = jax.random.uniform(key, ((din + 1) * dout,), jnp.float32, -bound, bound)
  return {"w": flat[:din * dout].reshape(din, dout), "b": flat[din * dout:]}


def batch_norm_init(c: int) -> tuple[dict, dict]:
  """(p, s) of a fresh BatchNorm2d: scale 1, bias 0, running mean 0, running var 1."""
  return ({"scale": jnp.ones((c,), jnp.float32), "bias": jnp.zeros((c,), jnp.float32)},
          {"mean": jnp.zeros((c,), jnp.float32), "var": jnp.ones((c,), jnp.float32)})
