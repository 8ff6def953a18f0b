"""The scorer's compute dtype (``ScorerConfig.dtype``): bf16 steps keep float32 state and
track float32 ones, bf16 checkpoints load and score, and checkpoints without the field are
float32 ones."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tsjax import config as config_lib
from tsjax import scorer
from tsjax.nn import checkpoint
from tsjax.scorer import train as scorer_train

CFG = config_lib.tiny().scorer  # the shapes of tests/test_scorer.py: one compile per dtype
BF16 = dataclasses.replace(CFG, dtype="bfloat16", epochs=1)
H, W = CFG.size
F32 = np.dtype(np.float32)
_score = jax.jit(scorer.score, static_argnames="dtype")


def _frames(n=16, seed=0):
  """Frame f: ψ = (f % 5) / 4, one bright square whose side grows with ψ on a grey table."""
  rng = np.random.default_rng(seed)
  psi = (np.arange(n) % 5 / 4.0).astype(np.float32)
  rgb = np.full((n, H, W, 3), 90, np.uint8)
  seg = np.zeros((n, H, W), np.int8)
  for f in range(n):
    side = 6 + int(20 * psi[f])
    r, c = rng.integers(0, H - side), rng.integers(0, W - side)
    seg[f, r:r + side, c:c + side] = 1
    rgb[f, r:r + side, c:c + side] = (220, 60, 40)
  return rgb, seg, psi


def _dtypes(tree):
  return [a.dtype for a in jax.tree_util.tree_leaves(tree)]


def test_dtype_fields_take_float32_or_bfloat16_only():
  assert CFG.dtype == "float32" and config_lib.IQLConfig().dtype == "float32"
  with pytest.raises(config_lib.ConfigError, match="scorer.dtype"):
    dataclasses.replace(CFG, dtype="float16")
  with pytest.raises(config_lib.ConfigError, match="IQLConfig.dtype"):
    config_lib.IQLConfig(dtype="bf16")
  cfg = config_lib.override(config_lib.quick(), [("scorer.dtype", "bfloat16"),
                                                 ("policy.dtype", "bfloat16")],
                            defaults={"policy": config_lib.policy_quick()})
  assert cfg.scorer.dtype == cfg.policy.dtype == "bfloat16"
  assert cfg.judge().dtype == cfg.member(1).dtype == "bfloat16"  # every recipe shares it


def test_bfloat16_step_keeps_float32_state_and_tracks_the_float32_step():
  """One Adam step from the same weights, batch and key in each dtype: the bf16 step's
  parameters, BN statistics and Adam moments are float32 (the same tree as the float32
  step's), its loss and statistics are within a few percent of the float32 ones, and the
  scores of the same weights agree to 0.02."""
  rgb, seg, psi = _frames(CFG.batch)
  params, state = scorer.init(jax.random.PRNGKey(0), CFG)
  ts = scorer.TrainState(params, state, scorer.optimizer().init(params))
  aug = scorer.Augment(CFG.translate_px, CFG.brightness, CFG.color)
  args = (rgb, seg, psi, jax.random.PRNGKey(1), jnp.float32(CFG.lr), aug)
  f32, loss32 = scorer.train_step(ts, *args)
  b16, loss16 = scorer.train_step(ts, *args, "bfloat16")
  assert jax.tree_util.tree_structure(b16) == jax.tree_util.tree_structure(f32)
  assert _dtypes(b16) == _dtypes(f32) == _dtypes(ts)
  assert set(_dtypes((b16.params, b16.state, b16.opt.mu, b16.opt.nu))) == {F32}
  assert loss16.dtype == F32
  np.testing.assert_allclose(loss16, loss32, rtol=0.05)
  for a, b, before in zip(*(jax.tree_util.tree_leaves(t.state) for t in (b16, f32, ts))):
    assert not np.array_equal(a, before)  # train mode moved the running statistics
    np.testing.assert_allclose(a, b, atol=0.03 * float(np.abs(b).max()))
  x = scorer.prepare(rgb, scorer.object_mask(seg))
  s32 = _score(f32.params, f32.state, x)
  s16 = _score(f32.params, f32.state, x, "bfloat16")
  assert s16.dtype == F32 and not np.array_equal(s16, s32)
  np.testing.assert_allclose(s16, s32, atol=0.02)


def test_a_bfloat16_checkpoint_holds_float32_weights_and_scores_in_bfloat16(tmp_path):
  rgb, seg, psi = _frames()
  path = str(tmp_path / "bf16.ckpt")
  scorer.fit(BF16, rgb, seg, psi, path, progress=False)
  tree, _ = checkpoint.load(path)
  assert set(_dtypes((tree["params"], tree["state"], tree["opt"][1:]))) == {F32}
  p, s, cfg = scorer.load(path)
  assert cfg == BF16 and cfg.dtype == "bfloat16"
  x = scorer.prepare(rgb[:CFG.batch], seg[:CFG.batch] > 0)
  got = np.asarray(_score(p, s, x, cfg.dtype))
  assert np.all((got >= 0) & (got <= 1))
  # The planner's score functions run the network in the dtype they are given.
  for fn in (scorer.make_score_fn(p, s, cfg.dtype),
             scorer.make_ensemble_score_fn([(p, s), (p, s)], dtype=cfg.dtype)):
    assert "bf16[" in str(jax.make_jaxpr(fn)(rgb[:2], seg[:2] > 0))
  assert "bf16[" not in str(jax.make_jaxpr(scorer.make_score_fn(p, s))(rgb[:2], seg[:2] > 0))
  assert scorer.is_finished(path, BF16)
  f32 = dataclasses.replace(BF16, dtype="float32")
  assert not scorer.is_finished(path, f32)
  with pytest.raises(checkpoint.CheckpointError, match="another"):
    scorer.fit(f32, rgb, seg, psi, path, progress=False)


def test_a_checkpoint_without_the_dtype_field_is_a_float32_one(tmp_path):
  params, state = scorer.init(jax.random.PRNGKey(0), CFG)
  ts = scorer.TrainState(params, state, scorer.optimizer().init(params))
  meta = scorer_train._checkpoint_meta(CFG, 16, CFG.epochs, [0.1] * CFG.epochs)
  del meta["scorer"]["dtype"]  # a recipe saved without the field
  path = str(tmp_path / "old.ckpt")
  checkpoint.save(path, ts._asdict(), meta)
  assert scorer.is_finished(path, CFG)
  assert not scorer.is_finished(path, dataclasses.replace(CFG, dtype="bfloat16"))
  assert scorer.load(path)[2] == CFG
