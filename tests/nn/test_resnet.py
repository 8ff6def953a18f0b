import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tsjax.nn import resnet

SMALL = resnet.ResNetConfig(in_channels=3, num_outputs=10, width=16)


def _shapes(config):
  return jax.eval_shape(lambda: resnet.init(jax.random.PRNGKey(0), config))


@pytest.mark.parametrize("num_outputs, count", [(1000, 11_689_512), (1, 11_177_025)])
def test_parameter_counts_match_torchvision(num_outputs, count):
  params, state = _shapes(resnet.ResNetConfig(num_outputs=num_outputs))
  assert resnet.num_params(params) == count
  # 20 BatchNorms (1 stem + 16 in blocks + 3 downsample), each with mean and var.
  assert resnet.num_params(state) == 2 * (64 + 4 * 64 + 4 * 128 + 4 * 256 + 4 * 512
                                          + 128 + 256 + 512)


def test_config_is_read_from_params():
  params, _ = _shapes(resnet.ResNetConfig(in_channels=4, num_outputs=7, width=8))
  assert resnet.config_of(params) == resnet.ResNetConfig(in_channels=4, num_outputs=7, width=8)


def _torchvision_shapes(config):
  """torchvision resnet18's state_dict key names and shapes, written out independently."""
  w = config.width
  shapes = {"conv1.weight": (w, config.in_channels, 7, 7)}

  def bn(pre, c):
    for suffix in ("weight", "bias", "running_mean", "running_var"):
      shapes[f"{pre}.{suffix}"] = (c,)

  bn("bn1", w)
  cin = w
  for stage, mult in enumerate((1, 2, 4, 8), start=1):
    c = w * mult
    for b in range(2):
      pre = f"layer{stage}.{b}"
      shapes[f"{pre}.conv1.weight"] = (c, cin, 3, 3)
      bn(f"{pre}.bn1", c)
      shapes[f"{pre}.conv2.weight"] = (c, c, 3, 3)
      bn(f"{pre}.bn2", c)
      if stage > 1 and b == 0:
        shapes[f"{pre}.downsample.0.weight"] = (c, cin, 1, 1)
        bn(f"{pre}.downsample.1", c)
      cin = c
  shapes["fc.weight"] = (config.num_outputs, 8 * w)
  shapes["fc.bias"] = (config.num_outputs,)
  return shapes


def _random_state_dict(config, seed=0):
  """A torchvision-format ResNet-18 state_dict with non-trivial BN statistics."""
  rng = np.random.default_rng(seed)
  sd = {}
  for name, shape in _torchvision_shapes(config).items():
    if name.endswith("running_var") or (name.endswith(".weight") and len(shape) == 1):
      sd[name] = rng.uniform(0.5, 1.5, shape).astype(np.float32)
    elif len(shape) == 4:
      std = np.sqrt(2.0 / (shape[0] * shape[2] * shape[3]))
      sd[name] = (std * rng.standard_normal(shape)).astype(np.float32)
    else:
      sd[name] = (0.1 * rng.standard_normal(shape)).astype(np.float32)
    if name.endswith("running_var"):
      sd[name.replace("running_var", "num_batches_tracked")] = np.array(7, np.int64)
  return sd


def _torch_resnet18(torch, sd, x_nchw, train=False):
  """torchvision's resnet18 forward written with torch.nn.functional, from a state_dict.

  In train mode the running statistics in ``sd`` are updated in place, as torch does.
  """
  F = torch.nn.functional

  def bn(x, pre):
    return F.batch_norm(x, sd[f"{pre}.running_mean"], sd[f"{pre}.running_var"],
                        sd[f"{pre}.weight"], sd[f"{pre}.bias"], training=train, momentum=0.1,
                        eps=1e-5)

  x = F.relu(bn(F.conv2d(x_nchw, sd["conv1.weight"], stride=2, padding=3), "bn1"))
  x = F.max_pool2d(x, 3, 2, 1)
  for stage in range(1, 5):
    for b in range(2):
      pre, stride = f"layer{stage}.{b}", 2 if stage > 1 and b == 0 else 1
      y = F.relu(bn(F.conv2d(x, sd[f"{pre}.conv1.weight"], stride=stride, padding=1),
                    f"{pre}.bn1"))
      y = bn(F.conv2d(y, sd[f"{pre}.conv2.weight"], padding=1), f"{pre}.bn2")
      if f"{pre}.downsample.0.weight" in sd:
        x = bn(F.conv2d(x, sd[f"{pre}.downsample.0.weight"], stride=stride),
               f"{pre}.downsample.1")
      x = F.relu(y + x)
  return x.mean(dim=(2, 3)) @ sd["fc.weight"].T + sd["fc.bias"]


@functools.partial(jax.jit, static_argnames=("train", "dtype"))
def _apply(params, state, x, train, dtype="float32"):
  return resnet.apply(params, state, x, train, dtype)


def test_from_torchvision_infers_config_and_round_trips():
  sd = _random_state_dict(SMALL)
  params, state = resnet.from_torchvision(sd)
  assert resnet.config_of(params) == SMALL
  back = resnet.to_torchvision(params, state)
  assert set(back) == {k for k in sd if not k.endswith("num_batches_tracked")}
  for k, v in back.items():
    np.testing.assert_array_equal(v, sd[k], err_msg=k)
  # Layouts: torch conv [out, in, kh, kw] -> HWIO, fc [out, in] -> [in, out].
  np.testing.assert_array_equal(params["stem"]["conv"][:, :, 1, 3],
                                sd["conv1.weight"][3, 1])
  np.testing.assert_array_equal(params["head"]["w"], sd["fc.weight"].T)
  np.testing.assert_array_equal(state["stages"][1][0]["down"]["bn"]["var"],
                                sd["layer2.0.downsample.1.running_var"])


def test_from_torchvision_rejects_bad_state_dicts():
  sd = _random_state_dict(SMALL)
  missing = {k: v for k, v in sd.items() if k != "layer3.1.bn2.running_mean"}
  with pytest.raises(resnet.StateDictError, match="layer3.1.bn2.running_mean"):
    resnet.from_torchvision(missing)
  wrong = dict(sd, **{"layer1.0.conv2.weight": np.zeros((16, 16, 1, 1), np.float32)})
  with pytest.raises(resnet.StateDictError, match="layer1.0.conv2.weight"):
    resnet.from_torchvision(wrong)
  extra = dict(sd, **{"layer5.0.conv1.weight": np.zeros((1,), np.float32)})
  with pytest.raises(resnet.StateDictError, match="layer5.0.conv1.weight"):
    resnet.from_torchvision(extra)


@pytest.mark.parametrize("train", [False, True])
def test_logits_match_torch_reference(train):
  torch = pytest.importorskip("torch")
  sd = _random_state_dict(SMALL, seed=1)
  params, state = resnet.from_torchvision(sd)
  x = np.random.default_rng(2).standard_normal((2, 64, 64, 3)).astype(np.float32)
  sd_t = {k: torch.from_numpy(np.array(v)) for k, v in sd.items()}
  with torch.no_grad():
    want = _torch_resnet18(torch, sd_t, torch.from_numpy(x.transpose(0, 3, 1, 2)), train)
  logits, new_state = _apply(params, state, x, train)
  assert logits.shape == (2, 10)
  want = want.numpy()
  assert 0.1 < np.abs(want).max() < 100.0  # a meaningful, O(1) comparison
  np.testing.assert_allclose(logits, want, rtol=1e-4, atol=1e-4 * np.abs(want).max())
  updated = resnet.to_torchvision(params, new_state)
  for k in ("bn1.running_mean", "layer2.0.downsample.1.running_var", "layer4.1.bn2.running_var"):
    np.testing.assert_allclose(updated[k], sd_t[k].numpy(), rtol=1e-4, atol=1e-5, err_msg=k)
    assert np.array_equal(updated[k], sd[k]) != train  # train mode moved the statistics


def test_init_and_features_shapes():
  params, state = resnet.init(jax.random.PRNGKey(0), SMALL)
  # torchvision's init: Kaiming normal (fan_out) convs, BN scale 1, Linear U(+-1/sqrt(in)).
  conv = params["stages"][2][0]["conv1"]  # [3, 3, 32, 64]
  np.testing.assert_allclose(np.std(conv), np.sqrt(2.0 / (9 * 64)), rtol=0.03)
  np.testing.assert_allclose(np.std(params["stem"]["conv"]), np.sqrt(2.0 / (49 * 16)), rtol=0.05)
  assert float(jnp.max(jnp.abs(params["head"]["w"]))) <= 1.0 / np.sqrt(128)
  np.testing.assert_array_equal(params["stages"][3][1]["bn2"]["scale"], 1.0)
  x = jnp.ones((2, 64, 96, 3))
  fmap, new_state = jax.eval_shape(lambda: resnet.features(params, state, x, True))
  assert fmap.shape == (2, 2, 3, 8 * SMALL.width)
  assert jax.tree_util.tree_structure(new_state) == jax.tree_util.tree_structure(state)
  cut_p, cut_s = ({"stem": t["stem"], "stages": t["stages"][:2]} for t in (params, state))
  fmap8, _ = jax.eval_shape(lambda: resnet.features(cut_p, cut_s, x, False))
  assert fmap8.shape == (2, 8, 12, 2 * SMALL.width)  # stride 8 after two stages
  out, _ = jax.eval_shape(lambda: resnet.apply(params, state, x, False))
  assert out.shape == (2, SMALL.num_outputs)
  sd = resnet.to_torchvision(params, state)
  assert {k: v.shape for k, v in sd.items()} == _torchvision_shapes(SMALL)
  assert len(sd) == 102  # torchvision's resnet18 keys without num_batches_tracked
  with pytest.raises(ValueError, match="B,H,W,C"):
    resnet.apply(params, state, jnp.ones((64, 64, 3)), False)



def test_bfloat16_logits_are_close_to_float32_on_the_same_weights():
  """The same weights computing in bf16, with batch statistics, give float32 logits and
  statistics close to the float32 ones: bf16 keeps 8 bits of mantissa (relative rounding
  2^-9 per value) and BN renormalises every layer, so the error stays near one layer's
  rounding. Measured at these shapes (seeds 0-2): logits within 3.1 % of their scale
  (4 images: the stage-4 statistics come from 16 values), running statistics within 1.6 %;
  eval mode (running statistics) within 0.6 %."""
  config = resnet.ResNetConfig(in_channels=3, num_outputs=10, width=8)
  params, state = resnet.init(jax.random.PRNGKey(0), config)
  x = np.random.default_rng(0).standard_normal((4, 64, 64, 3)).astype(np.float32)
  want, want_s = _apply(params, state, x, True)
  got, got_s = _apply(params, state, x, True, "bfloat16")
  assert got.dtype == jnp.float32 and not np.array_equal(got, want)  # bf16 did run
  assert all(a.dtype == jnp.float32 for a in jax.tree_util.tree_leaves(got_s))
  scale = float(np.abs(want).max())
  assert scale > 0.1  # a meaningful comparison
  np.testing.assert_allclose(got, want, atol=0.06 * scale)
  for a, b in zip(jax.tree_util.tree_leaves(got_s), jax.tree_util.tree_leaves(want_s)):
    np.testing.assert_allclose(a, b, atol=0.03 * float(np.abs(b).max()))
