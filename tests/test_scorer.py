import dataclasses
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest


from tsjax import config as config_lib  # noqa: E402
from tsjax import scorer  # noqa: E402
from tsjax.nn import checkpoint, preprocess  # noqa: E402

# Every training test uses the tiny preset's shapes, so the train step compiles once.
CFG = config_lib.tiny().scorer
H, W = CFG.size


def _frames(n=16, seed=0):
  """Synthetic frames whose label is readable from the image: frame f has ψ = (f % 5) / 4
  and one bright object square whose side grows with ψ, on a grey table."""
  rng = np.random.default_rng(seed)
  psi = (np.arange(n) % 5 / 4.0).astype(np.float32)
  rgb = np.full((n, H, W, 3), 90, np.uint8)
  seg = np.zeros((n, H, W), np.int8)
  for f in range(n):
    side = 6 + int(20 * psi[f])
    r, c = rng.integers(0, H - side), rng.integers(0, W - side)
    seg[f, r:r + side, c:c + side] = 1
    rgb[f, r:r + side, c:c + side] = (220, 60, 40)
  seg[:, 0, :] = -1  # a row that hits nothing
  return rgb, seg, psi


# ---------------------------------------------------------------------------- metrics


def test_precision_recall_by_hand():
  scores = np.array([0.90, 0.80, 0.95, 0.30, 0.86, 0.85])
  positive = np.array([1, 1, 0, 0, 1, 0], bool)
  # called tidy (>= 0.85): frames 0, 2, 4, 5; true positives 0 and 4.
  p, r = scorer.precision_recall(scores, positive, 0.85)
  assert p == pytest.approx(2 / 4) and r == pytest.approx(2 / 3)
  p, r = scorer.precision_recall(scores, positive, 0.99)  # nothing called tidy
  assert (p, r) == (1.0, 0.0)
  p, r = scorer.precision_recall(scores, positive, 0.0)  # everything called tidy
  assert p == pytest.approx(3 / 6) and r == 1.0


def test_recall_by_group_by_hand():
  scores = np.array([0.90, 0.80, 0.95, 0.30, 0.86, 0.10])
  positive = np.array([1, 1, 0, 1, 1, 0], bool)
  groups = np.array(["office", "office", "office", "bathroom", "bathroom", "coffee"])
  # office: tidy frames 0 (passed) and 1 (not); bathroom: 3 (not) and 4 (passed);
  # coffee has no tidy frame.
  assert scorer.recall_by_group(scores, positive, groups, 0.85) == {
      "office": 0.5, "bathroom": 0.5, "coffee": None}
  assert scorer.recall_by_group(scores, positive, groups, 0.5) == {
      "office": 1.0, "bathroom": 0.5, "coffee": None}
  res = scorer.evaluate(scores, np.where(positive, 1.0, 0.0), groups=groups)
  assert res["recall@0.85_by_group"]["office"] == 0.5
  assert "recall@0.85_by_group" not in scorer.evaluate(scores, positive * 1.0)
  with pytest.raises(ValueError, match="5 groups"):
    scorer.recall_by_group(scores, positive, groups[:5])


def test_pr_curve_is_monotone_in_recall():
  rng = np.random.default_rng(0)
  positive = rng.random(200) < 0.2
  scores = np.clip(positive * 0.5 + rng.random(200) * 0.6, 0, 1)
  curve = scorer.pr_curve(scores, positive)
  assert curve["xi"][0] == 0.0 and curve["xi"][-1] == 1.0 and len(curve["xi"]) == 101
  assert np.all(np.diff(curve["recall"]) <= 0)
  assert curve["recall"][0] == 1.0 and curve["precision"][0] == pytest.approx(positive.mean())


def test_rankdata_averages_ties():
  np.testing.assert_array_equal(scorer.rankdata([10, 20, 20, 30]), [1, 2.5, 2.5, 4])
  np.testing.assert_array_equal(scorer.rankdata([3, 1, 3, 3]), [3, 1, 3, 3])


def test_spearman_with_ties_by_hand():
  # ranks x = 1..5, ranks y = [1.5, 1.5, 3.5, 3.5, 5]; centred: dx = [-2,-1,0,1,2],
  # dy = [-1.5,-1.5,.5,.5,2]; sum dx*dy = 9, sum dx² = 10, sum dy² = 9 -> 9 / sqrt(90).
  x, y = [1, 2, 3, 4, 5], [1, 1, 2, 2, 3]
  assert scorer.spearman(x, y) == pytest.approx(9 / math.sqrt(90))
  assert scorer.spearman(x, y[::-1]) == pytest.approx(-9 / math.sqrt(90))
  assert scorer.spearman([1, 5, 2], [10, 50, 20]) == pytest.approx(1.0)  # monotone
  assert math.isnan(scorer.spearman(x, [2] * 5))


def test_pessimistic_ensemble_by_hand():
  """Members (0.9, 0.5) and (0.7, 0.5): means 0.8 and 0.5, standard deviations 0.1 and 0;
  with κ = 1 two members give the lower score, with κ = 2 mean - 2 std."""
  s = jnp.array([[0.9, 0.5], [0.7, 0.5]])
  np.testing.assert_allclose(scorer.pessimistic(s, 0.0), [0.8, 0.5], atol=1e-6)
  np.testing.assert_allclose(scorer.pessimistic(s, 1.0), [0.7, 0.5], atol=1e-6)
  np.testing.assert_allclose(scorer.pessimistic(s, 2.0), [0.6, 0.5], atol=1e-6)


def test_ensemble_score_fn_mean_and_pessimism():
  rng = np.random.default_rng(0)
  rgb = rng.integers(0, 255, (3,) + tuple(CFG.size) + (3,), dtype=np.uint8)
  mask = np.ones((3,) + tuple(CFG.size), bool)
  members = [scorer.init(jax.random.PRNGKey(k), CFG) for k in range(2)]
  one = [np.asarray(scorer.make_score_fn(*m)(rgb, mask)) for m in members]
  assert not np.allclose(one[0], one[1])
  mean = scorer.make_ensemble_score_fn(members)(rgb, mask)
  low = scorer.make_ensemble_score_fn(members, pessimism=1.0)(rgb, mask)
  np.testing.assert_allclose(mean, (one[0] + one[1]) / 2, atol=1e-5)
  np.testing.assert_allclose(low, np.minimum(one[0], one[1]), atol=1e-5)
  with pytest.raises(ValueError, match="pessimism"):
    scorer.make_ensemble_score_fn(members, pessimism=-0.5)


def test_evaluate_of_a_perfect_scorer():
  psi = np.tile(np.arange(5) / 4.0, 10)
  res = scorer.evaluate(psi, psi)
  assert res["val_mse"] == 0.0
  assert res["precision@0.85"] == 1.0 and res["recall@0.85"] == 1.0
  assert res["spearman_t"] == pytest.approx(1.0)
  assert res["mean_score_by_t"] == pytest.approx([0, 0.25, 0.5, 0.75, 1.0])
  # The binary ablation's MSE is against its own labels (1 only at t = T).
  binary = scorer.evaluate(psi, psi, binary=True)
  assert binary["val_mse"] == pytest.approx(np.mean([0, .25**2, .5**2, .75**2, 0]))


def test_targets_and_frame_index():
  psi = np.array([0, 0.25, 0.5, 0.75, 1.0], np.float32)
  np.testing.assert_array_equal(scorer.targets(psi, binary=True), [0, 0, 0, 0, 1])
  np.testing.assert_array_equal(scorer.targets(psi, binary=False), psi)
  np.testing.assert_array_equal(scorer.frame_index(psi, 5), [1, 2, 3, 4, 5])
  assert scorer.mean_by_t([0.1, 0.3, 0.9], [1, 1, 3], 3) == pytest.approx([0.2, None, 0.9])


# ------------------------------------------------------------------------------ input


def test_object_mask_drops_table_and_nothing():
  seg = np.array([[-1, 0, 1], [2, 0, 9]], np.int8)
  np.testing.assert_array_equal(scorer.object_mask(seg), [[0, 0, 1], [1, 0, 1]])


def test_prepare_removes_the_background():
  rng = np.random.default_rng(0)
  rgb = rng.integers(0, 256, (2, 6, 8, 3), dtype=np.uint8)
  mask = rng.random((2, 6, 8)) < 0.5
  x = np.asarray(scorer.prepare(rgb, mask))
  mean, std = np.array(preprocess.IMAGENET_MEAN), np.array(preprocess.IMAGENET_STD)
  np.testing.assert_allclose(x[~mask], np.broadcast_to(-mean / std, x[~mask].shape),
                             rtol=1e-6)
  np.testing.assert_allclose(x[mask], (rgb[mask] / 255.0 - mean) / std, rtol=1e-5, atol=1e-6)
  # A float image in [0, 1] (e.g. a composite) gives the same input.
  np.testing.assert_allclose(scorer.prepare(rgb / 255.0, mask), x, atol=1e-6)
  with pytest.raises(ValueError, match="prepare"):
    scorer.prepare(rgb, mask[0])


def test_augment_only_shifts_and_scales():
  rng = np.random.default_rng(1)
  rgb = rng.random((3, 10, 12, 3)).astype(np.float32)
  mask = rng.random((3, 10, 12)) < 0.5
  key = jax.random.PRNGKey(3)
  same, same_mask = scorer.augment(key, rgb, mask, scorer.Augment(0, 0.0, 0.0))
  np.testing.assert_allclose(same, rgb)
  np.testing.assert_array_equal(same_mask, mask)
  moved, moved_mask = (np.asarray(a) for a in
                       scorer.augment(key, rgb, mask, scorer.Augment(2, 0.0, 0.0)))
  # The result is the input shifted by one (dr, dc) in [-2, 2]² (no flip), zeros coming in.
  matches = []
  for dr in range(-2, 3):
    for dc in range(-2, 3):
      pad = np.pad(rgb, ((0, 0), (2, 2), (2, 2), (0, 0)))
      want = pad[:, 2 + dr:2 + dr + 10, 2 + dc:2 + dc + 12]
      want_mask = np.pad(mask, ((0, 0), (2, 2), (2, 2)))[:, 2 + dr:2 + dr + 10,
                                                        2 + dc:2 + dc + 12]
      if np.array_equal(moved, want) and np.array_equal(moved_mask, want_mask):
        matches.append((dr, dc))
  assert len(matches) == 1
  bright, _ = scorer.augment(key, rgb, mask, scorer.Augment(0, 0.1, 0.05))
  ratio = np.asarray(bright) / np.maximum(rgb, 1e-6)
  unclipped = np.asarray(bright) < 1.0
  assert np.all((ratio[unclipped] > 0.85) & (ratio[unclipped] < 1.16))


# --------------------------------------------------------------------------- training


def test_loss_decreases_and_score_is_in_unit_interval(tmp_path):
  rgb, seg, psi = _frames()
  cfg = dataclasses.replace(CFG, epochs=8)
  params, state, history = scorer.fit(cfg, rgb, seg, psi, str(tmp_path / "s.ckpt"),
                                      progress=False)
  assert len(history) == 8
  assert history[-1] < 0.6 * history[0], history
  s = scorer.predict(params, state, rgb, seg, batch=CFG.eval_batch)
  assert s.shape == (16,) and np.all((s >= 0) & (s <= 1))
  fn = scorer.make_score_fn(params, state)
  np.testing.assert_allclose(fn(rgb[:4], seg[:4] > 0), s[:4], atol=1e-5)
  p2, s2, cfg2 = scorer.load(str(tmp_path / "s.ckpt"))
  assert cfg2 == cfg
  np.testing.assert_array_equal(p2["head"]["w"], params["head"]["w"])


class _Interrupt(Exception):
  pass


def _interrupt_after_first_epoch(epochs_done, _):
  if epochs_done == 1:
    raise _Interrupt


def test_resume_after_an_interruption_gives_the_same_weights(tmp_path):
  rgb, seg, psi = _frames()
  cfg = dataclasses.replace(CFG, epochs=2)
  full, _, hist_full = scorer.fit(cfg, rgb, seg, psi, str(tmp_path / "a.ckpt"), progress=False)
  path = str(tmp_path / "b.ckpt")
  with pytest.raises(_Interrupt):
    scorer.fit(cfg, rgb, seg, psi, path, progress=False, on_epoch=_interrupt_after_first_epoch)
  assert checkpoint.load(path)[1]["epochs_done"] == 1
  assert not scorer.is_finished(path, cfg)
  resumed, _, hist = scorer.fit(cfg, rgb, seg, psi, path, progress=False)
  assert scorer.is_finished(path, cfg)
  assert hist == hist_full
  for a, b in zip(jax.tree_util.tree_leaves(full), jax.tree_util.tree_leaves(resumed)):
    np.testing.assert_array_equal(a, b)
  # A checkpoint of another recipe is refused, not silently mixed.
  with pytest.raises(checkpoint.CheckpointError, match="another"):
    scorer.fit(dataclasses.replace(cfg, lr=0.5), rgb, seg, psi, path,
               progress=False)


def test_nan_loss_stops_at_its_step_and_keeps_the_last_good_checkpoint(tmp_path):
  rgb, seg, psi = _frames()
  cfg = dataclasses.replace(CFG, epochs=2)
  path = str(tmp_path / "n.ckpt")
  with pytest.raises(_Interrupt):
    scorer.fit(cfg, rgb, seg, psi, path, progress=False, on_epoch=_interrupt_after_first_epoch)
  good, _ = checkpoint.load(path)
  bad = psi.copy()
  bad[5] = np.nan
  # Epoch 2 (index 1) visits frames in this order, batch by batch; steps 0-1 were epoch 1.
  order = np.random.default_rng((cfg.seed, 1)).permutation(len(psi))
  step = 2 + int(np.flatnonzero(order == 5)[0]) // cfg.batch
  with pytest.raises(scorer.TrainingDiverged, match=f"step {step} ") as e:
    scorer.fit(cfg, rgb, seg, bad, path, progress=False)
  assert e.value.step == step and "kept the checkpoint after epoch 1" in str(e.value)
  kept, meta = checkpoint.load(path)
  assert meta["epochs_done"] == 1
  for a, b in zip(jax.tree_util.tree_leaves(good), jax.tree_util.tree_leaves(kept)):
    np.testing.assert_array_equal(a, b)


def test_fit_refuses_too_few_frames_and_wrong_size(tmp_path):
  rgb, seg, psi = _frames(n=4)
  with pytest.raises(ValueError, match="fewer than one batch"):
    scorer.fit(CFG, rgb, seg, psi, str(tmp_path / "x.ckpt"), progress=False)
  with pytest.raises(ValueError, match="config wants"):
    scorer.fit(CFG, rgb[:, :32], seg[:, :32], psi, str(tmp_path / "x.ckpt"), progress=False)


def test_plots_are_written(tmp_path):
  psi = np.tile(np.arange(5) / 4.0, 8)
  rng = np.random.default_rng(0)
  results = {"scorer": scorer.evaluate(np.clip(psi + 0.1 * rng.standard_normal(40), 0, 1),
                                       psi),
             "judge": scorer.evaluate(psi, psi)}
  scorer.plot_precision_recall(results, str(tmp_path / "pr.png"))
  scorer.plot_score_by_t(results, str(tmp_path / "t.png"))
  for name in ("pr.png", "t.png"):
    with open(tmp_path / name, "rb") as f:
      assert f.read(8) == b"\x89PNG\r\n\x1a\n"
  assert sorted(os.listdir(tmp_path)) == ["pr.png", "t.png"]  # no .tmp left


# --------------------------------------------------------------------------- ensembles


def _members(seeds=(0, 2), epochs=1):
  return [dataclasses.replace(CFG, epochs=epochs, seed=s) for s in seeds]


def _max_difference(a, b):
  return max(float(np.max(np.abs(np.asarray(x, np.float64) - np.asarray(y, np.float64))))
             for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)))


def test_members_trained_together_see_their_own_batches(tmp_path):
  """One pass feeding two members gives each the weights it gets alone: bitwise when the
  members step in turn; when their steps are one vmapped step, up to float rounding (XLA
  computes the vmapped convolutions as grouped ones). Measured on this CPU after one
  epoch (4 Adam steps at lr 1e-3): weights within 3.2e-5 of training alone, losses within
  a relative 1e-6; the bounds below leave a margin of about 6 and 10."""
  rgb, seg, psi = _frames(n=32)
  cfgs = _members()
  alone = [scorer.fit(c, rgb, seg, psi, str(tmp_path / f"a{k}.ckpt"), progress=False)
           for k, c in enumerate(cfgs)]
  from tsjax.data import stream
  source = stream.ArrayFrames(rgb, seg, psi)
  loop = scorer.fit_ensemble(cfgs, source, [str(tmp_path / f"l{k}.ckpt") for k in range(2)],
                             vmap=False, progress=False)
  vmapped = scorer.fit_ensemble(cfgs, source, [str(tmp_path / f"v{k}.ckpt") for k in range(2)],
                                vmap=True, progress=False)
  for k in range(2):
    with open(tmp_path / f"a{k}.ckpt", "rb") as f, open(tmp_path / f"l{k}.ckpt", "rb") as g:
      assert f.read() == g.read()  # the same checkpoint, byte for byte
    assert loop[k][2] == alone[k][2]
    assert _max_difference(alone[k][:2], vmapped[k][:2]) < 2e-4
    np.testing.assert_allclose(vmapped[k][2], alone[k][2], rtol=1e-5)
    _, meta = checkpoint.load(str(tmp_path / f"v{k}.ckpt"))
    assert meta["epochs_done"] == 1 and meta["scorer"]["seed"] == cfgs[k].seed
  assert _max_difference(alone[0][:2], alone[1][:2]) > 1e-2  # two different networks
  with pytest.raises(ValueError, match="more than the seed"):
    scorer.fit_ensemble([cfgs[0], dataclasses.replace(cfgs[1], lr=0.5)], source,
                        [str(tmp_path / "x0.ckpt"), str(tmp_path / "x1.ckpt")],
                        progress=False)


def test_an_interrupted_ensemble_resumes_to_the_same_weights(tmp_path):
  """Interrupted after epoch 1, the vmapped ensemble continues to the weights of an
  uninterrupted run; a member already further on trains in a group of its own."""
  from tsjax.data import stream
  rgb, seg, psi = _frames()
  source = stream.ArrayFrames(rgb, seg, psi)
  cfgs = _members(epochs=2)
  full = scorer.fit_ensemble(cfgs, source, [str(tmp_path / f"f{k}.ckpt") for k in range(2)],
                             progress=False)
  paths = [str(tmp_path / f"r{k}.ckpt") for k in range(2)]
  with pytest.raises(_Interrupt):
    scorer.fit_ensemble(cfgs, source, paths, progress=False,
                        on_epoch=_interrupt_after_first_epoch)
  assert [checkpoint.load(p)[1]["epochs_done"] for p in paths] == [1, 1]
  resumed = scorer.fit_ensemble(cfgs, source, paths, progress=False)
  for a, b in zip(full, resumed):
    assert a[2] == b[2]
    assert _max_difference(a[:2], b[:2]) == 0.0
  assert all(scorer.is_finished(p, c) for p, c in zip(paths, cfgs))
  # Member 0 finished, member 1 not started: member 1 trains alone, like ``fit``.
  os.remove(paths[1])
  again = scorer.fit_ensemble(cfgs, source, paths, progress=False)
  alone = scorer.fit(cfgs[1], rgb, seg, psi, str(tmp_path / "alone.ckpt"), progress=False)
  assert _max_difference(again[1][:2], alone[:2]) == 0.0
  assert _max_difference(again[0][:2], resumed[0][:2]) == 0.0


def test_divergence_is_reported_at_its_first_step_whatever_log_every(tmp_path):
  """The losses reach the host every ``log_every`` steps; a NaN is still reported at the
  step where it first appeared, and no checkpoint is written for the bad epoch."""
  rgb, seg, psi = _frames(n=48)  # 6 steps an epoch
  bad = psi.copy()
  order = np.random.default_rng((CFG.seed, 0)).permutation(len(psi))
  bad[order[3 * CFG.batch + 1]] = np.nan  # frame of step 3
  for log_every in (1, 4, 50):
    cfg = dataclasses.replace(CFG, log_every=log_every)
    path = str(tmp_path / f"n{log_every}.ckpt")
    with pytest.raises(scorer.TrainingDiverged, match="step 3 ") as e:
      scorer.fit(cfg, rgb, seg, bad, path, progress=False)
    assert e.value.step == 3 and "no checkpoint kept" in str(e.value)
    assert not os.path.exists(path)


def test_a_checkpoint_without_a_later_config_key_still_resumes(tmp_path):
  """A checkpoint whose stored recipe lacks a key ``ScorerConfig`` has since gained (here
  log_every) is the same recipe with that key at its default; another value is not."""
  rgb, seg, psi = _frames(n=8)
  cfg = dataclasses.replace(CFG, epochs=0)
  path = str(tmp_path / "old.ckpt")
  scorer.fit(cfg, rgb, seg, psi, path, progress=False)
  tree, meta = checkpoint.load(path)
  del meta["scorer"]["log_every"]
  checkpoint.save(path, tree, meta)
  assert scorer.is_finished(path, cfg)
  scorer.fit(cfg, rgb, seg, psi, path, progress=False)  # resumes: no CheckpointError
  assert not scorer.is_finished(path, dataclasses.replace(cfg, log_every=7))
  with pytest.raises(checkpoint.CheckpointError, match="another"):
    scorer.fit(dataclasses.replace(cfg, log_every=7), rgb, seg, psi, path, progress=False)
