"""ResNet-18 (He et al. 2016; torchvision's ``resnet18``) as pure functions, with
torchvision ``state_dict`` interop.

The paper's tidiness scorer Psi_theta (§V-A) and the IQL trunks (§V-B) are ResNet-18s:
7x7/2 stem conv + BN + ReLU + 3x3/2 max-pool, four stages of two BasicBlocks with widths
width * [1, 2, 4, 8] (stride 2 at the first block of stages 2-4, where a 1x1/2 conv + BN
downsamples the shortcut), global average pooling and a linear head.

Trees (``params`` trainable, ``state`` the BN running statistics):
  params = {"stem": {"conv" [7,7,Cin,w], "bn": {"scale","bias"}},
            "stages": [[block, block] x 4], "head": {"w" [8w, num_outputs], "b"}}
  block  = {"conv1", "bn1", "conv2", "bn2"[, "down": {"conv" [1,1,.,.], "bn"}]}
  state mirrors the "bn" entries with {"mean", "var"}.
The architecture is fixed, so the config is read off the shapes: ``apply`` needs none.
Parameters and statistics are float32; ``dtype`` (static) is the dtype the convolutions and
activations compute in (float32 or bfloat16), batch norm computing its statistics in float32
(``layers.batch_norm``); the pooled features, the head and the output are float32.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from tsjax.nn import layers

Array = jax.Array

BLOCKS = (2, 2, 2, 2)  # BasicBlocks per stage (ResNet-18)
MULTIPLIERS = (1, 2, 4, 8)  # stage widths as multiples of ``width``


@dataclasses.dataclass(frozen=True)
class ResNetConfig:
  in_channels: int = 3
  num_outputs: int = 1000
  width: int = 64


def config_of(params: dict) -> ResNetConfig:
  """The config a params tree was built with, read from its shapes."""
  stem = params["stem"]["conv"]
  return ResNetConfig(in_channels=int(stem.shape[2]),
                      num_outputs=int(params["head"]["w"].shape[1]), width=int(stem.shape[3]))


def _stride(stage: int, block: int) -> int:
  return 2 if stage > 0 and block == 0 else 1


def _blocks(config: ResNetConfig):
  """(stage, block, Cin, Cout, has_downsample) of every BasicBlock, in order."""
  cin = config.width
  for stage, (n_blocks, mult) in enumerate(zip(BLOCKS, MULTIPLIERS)):
    cout = config.width * mult
    for b in range(n_blocks):
      yield stage, b, cin, cout, _stride(stage, b) != 1 or cin != cout
      cin = cout


def _conv_shapes(config: ResNetConfig) -> list[tuple[int, int, int, int]]:
  """Every conv weight's shape, in the order ``init`` assigns them."""
  shapes = [(7, 7, config.in_channels, config.width)]
  for _, _, cin, cout, down in _blocks(config):
    shapes += [(3, 3, cin, cout), (3, 3, cout, cout)] + ([(1, 1, cin, cout)] if down else [])
  return shapes


def init(key: Array, config: ResNetConfig = ResNetConfig()) -> tuple[dict, dict]:
  """Fresh (params, state) with torchvision's initialisation. Consumes ``key``."""
  key_conv, key_head = jax.random.split(key)
  convs = iter(layers.conv_inits(key_conv, _conv_shapes(config)))
  bn_p, bn_s = layers.batch_norm_init(config.width)
  params = {"stem": {"conv": next(convs), "bn": bn_p}, "stages": [[] for _ in BLOCKS]}
  state = {"stem": {"bn": bn_s}, "stages": [[] for _ in BLOCKS]}
  for stage, _, _, cout, down in _blocks(config):
    p_blk, s_blk = {}, {}
    p_blk["conv1"] = next(convs)
    p_blk["bn1"], s_blk["bn1"] = layers.batch_norm_init(cout)
    p_blk["conv2"] = next(convs)
    p_blk["bn2"], s_blk["bn2"] = layers.batch_norm_init(cout)
    if down:
      bn_p, bn_s = layers.batch_norm_init(cout)
      p_blk["down"] = {"conv": next(convs), "bn": bn_p}
      s_blk["down"] = {"bn": bn_s}
    params["stages"][stage].append(p_blk)
    state["stages"][stage].append(s_blk)
  params["head"] = layers.dense_init(key_head, MULTIPLIERS[-1] * config.width,
                                     config.num_outputs)
  return params, state


def _block(p: dict, s: dict, x: Array, stride: int, train: bool) -> tuple[Array, dict]:
  """BasicBlock: relu(bn2(conv2(relu(bn1(conv1(x))))) + shortcut(x))."""
  new_s = {}
  y = layers.conv2d(p["conv1"], x, stride, 1)
  y, new_s["bn1"] = layers.batch_norm(p["bn1"], s["bn1"], y, train)
  y = layers.relu(y)
  y = layers.conv2d(p["conv2"], y, 1, 1)
  y, new_s["bn2"] = layers.batch_norm(p["bn2"], s["bn2"], y, train)
  if "down" in p:
    shortcut = layers.conv2d(p["down"]["conv"], x, stride, 0)
    shortcut, bn = layers.batch_norm(p["down"]["bn"], s["down"]["bn"], shortcut, train)
    new_s["down"] = {"bn": bn}
  else:
    shortcut = x
  return layers.relu(y + shortcut), new_s


def features(params: dict, state: dict, x: Array, train: bool,
             dtype=jnp.float32) -> tuple[Array, dict]:
  """The stride-32 feature map before pooling.

  It runs the stem and the stages ``params["stages"]`` holds, so a tree cut to its first k
  stages gives the stride-2^(k+1) map of width * MULTIPLIERS[k-1] channels.

  Args:
    params, state: from ``init`` or ``from_torchvision`` (float32).
    x: [B, H, W_, Cin] float32 (e.g. ImageNet-normalised RGB).
    train: batch statistics and updated running stats (True) or running stats (False).
    dtype: compute dtype (static): ``x`` is cast to it, the weights follow.

  Returns:
    (fmap [B, ceil(H/32), ceil(W_/32), 8*width] in ``dtype``, new_state float32).
  """
  if x.ndim != 4:
    raise ValueError(f"resnet: x must be [B,H,W,C], got shape {x.shape}")
  x = layers.cast(x, jnp.dtype(dtype))
  new_state = {"stem": {}, "stages": []}
  y = layers.conv2d(params["stem"]["conv"], x, 2, 3)
  y, new_state["stem"]["bn"] = layers.batch_norm(params["stem"]["bn"], state["stem"]["bn"], y,
                                                 train)
  y = layers.max_pool(layers.relu(y), 3, 2, 1)
  for stage, (p_stage, s_stage) in enumerate(zip(params["stages"], state["stages"])):
    s_new = []
    for b, (p_blk, s_blk) in enumerate(zip(p_stage, s_stage)):
      y, s_b = _block(p_blk, s_blk, y, _stride(stage, b), train)
      s_new.append(s_b)
    new_state["stages"].append(s_new)
  return y, new_state


def apply(params: dict, state: dict, x: Array, train: bool,
          dtype=jnp.float32) -> tuple[Array, dict]:
  """ResNet-18 forward pass: x [B, H, W_, Cin] float32 -> (out [B, num_outputs] float32,
  new_state), the trunk computing in ``dtype`` (static, ``features``) and the global
  average pool and the head in float32.

  In eval mode (``train=False``) and float32 this equals torchvision's ``resnet18`` on the
  same weights (``from_torchvision``) and the NCHW transpose of ``x``.
  """
  fmap, new_state = features(params, state, x, train, dtype)
  pooled = layers.global_avg_pool(layers.cast(fmap, jnp.float32))
  return layers.dense(params["head"], pooled), new_state


def num_params(params) -> int:
  """Number of scalars in a pytree of arrays (or of ``jax.ShapeDtypeStruct``s)."""
  return sum(math.prod(getattr(leaf, "shape", np.shape(leaf)))
             for leaf in jax.tree_util.tree_leaves(params))


# ------------------------------------------------------------------ torchvision interop


class StateDictError(ValueError):
  """A torchvision state_dict that is not a ResNet-18 (missing key or wrong shape)."""


def _bn_names(prefix: str) -> tuple[dict, dict]:
  return ({"scale": f"{prefix}.weight", "bias": f"{prefix}.bias"},
          {"mean": f"{prefix}.running_mean", "var": f"{prefix}.running_var"})


def _torch_names(params: dict) -> tuple[dict, dict]:
  """Trees shaped like (params, state) whose leaves are torchvision key names."""
  stem_bn_p, stem_bn_s = _bn_names("bn1")
  p_names = {"stem": {"conv": "conv1.weight", "bn": stem_bn_p}, "stages": [],
             "head": {"w": "fc.weight", "b": "fc.bias"}}
  s_names = {"stem": {"bn": stem_bn_s}, "stages": []}
  for i, p_stage in enumerate(params["stages"]):
    p_names["stages"].append([])
    s_names["stages"].append([])
    for b, p_blk in enumerate(p_stage):
      pre = f"layer{i + 1}.{b}"
      pn, sn = {"conv1": f"{pre}.conv1.weight", "conv2": f"{pre}.conv2.weight"}, {}
      pn["bn1"], sn["bn1"] = _bn_names(f"{pre}.bn1")
      pn["bn2"], sn["bn2"] = _bn_names(f"{pre}.bn2")
      if "down" in p_blk:
        down_p, down_s = _bn_names(f"{pre}.downsample.1")
        pn["down"] = {"conv": f"{pre}.downsample.0.weight", "bn": down_p}
        sn["down"] = {"bn": down_s}
      p_names["stages"][i].append(pn)
      s_names["stages"][i].append(sn)
  return p_names, s_names


def _to_torch_layout(name: str, a: np.ndarray) -> np.ndarray:
  if a.ndim == 4:  # conv HWIO -> OIHW
    return a.transpose(3, 2, 0, 1)
  return a.T if name == "fc.weight" else a  # dense [Din, Dout] -> [out, in]


def _from_torch_layout(name: str, a: np.ndarray) -> np.ndarray:
  if a.ndim == 4:  # conv OIHW -> HWIO
    return a.transpose(2, 3, 1, 0)
  return a.T if name == "fc.weight" else a


def from_torchvision(state_dict) -> tuple[dict, dict]:
  """(params, state) from a torchvision ResNet-18 ``state_dict``.

  Args:
    state_dict: mapping of torchvision key names (``conv1.weight`` [out,in,kh,kw],
      ``bn1.running_mean``, ``layer2.0.downsample.0.weight``, ``fc.weight`` [out,in], ...)
      to arrays (numpy, or torch tensors: anything ``np.asarray`` takes after ``.numpy()``).
      ``num_batches_tracked`` entries are ignored. Width, input channels and the number of
      outputs are read from the shapes.

  Raises:
    StateDictError: a key is missing or has the wrong shape (named in the message).
  """
  sd = {k: _numpy(v) for k, v in state_dict.items() if not k.endswith("num_batches_tracked")}
  for key in ("conv1.weight", "fc.weight"):
    if key not in sd:
      raise StateDictError(f"from_torchvision: missing key {key!r}")
  width, in_channels = sd["conv1.weight"].shape[:2]
  config = ResNetConfig(in_channels=int(in_channels), num_outputs=int(sd["fc.weight"].shape[0]),
                        width=int(width))
  like_p, like_s = jax.eval_shape(lambda: init(jax.random.PRNGKey(0), config))
  p_names, s_names = _torch_names(like_p)

  def take(name, like):
    if name not in sd:
      raise StateDictError(f"from_torchvision: missing key {name!r}")
    a = _from_torch_layout(name, sd[name])
    if a.shape != like.shape:
      want = _to_torch_layout(name, np.empty(like.shape, np.int8)).shape
      raise StateDictError(f"from_torchvision: {name!r} has shape {sd[name].shape}, "
                           f"expected {want} for {config}")
    return jnp.asarray(a, jnp.float32)

  used = set(jax.tree_util.tree_leaves((p_names, s_names)))
  extra = sorted(set(sd) - used)
  if extra:
    raise StateDictError(f"from_torchvision: unexpected key {extra[0]!r} (not a ResNet-18)")
  return (jax.tree_util.tree_map(take, p_names, like_p),
          jax.tree_util.tree_map(take, s_names, like_s))


def to_torchvision(params: dict, state: dict) -> dict:
  """The inverse of ``from_torchvision``: a dict of torchvision key names -> numpy arrays."""
  p_names, s_names = _torch_names(params)
  out = {}
  for names, tree in ((p_names, params), (s_names, state)):
    for name, a in zip(jax.tree_util.tree_leaves(names), jax.tree_util.tree_leaves(tree)):
      out[name] = np.ascontiguousarray(_to_torch_layout(name, np.asarray(a)))
  return out


def _numpy(v) -> np.ndarray:
  if hasattr(v, "detach"):  # a torch tensor, without importing torch
    v = v.detach().cpu().numpy()
  return np.asarray(v)
