import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tsjax import dynamics, iql, losses, perception, validity
from tsjax.nn import checkpoint
from tsjax.types import PatchScene


SIZE = (48, 64)
GRID = (6, 8)
CFG = dataclasses.replace(iql.tiny(), grid=GRID, patch_size=16)


def blob_scene(seed: int, n: int = 3, valid=(True, True, False), patch: int = 16) -> PatchScene:
  """Random soft ellipses as patches over a random background (cf. tests/test_dynamics.py)."""
  rng = np.random.default_rng(seed)
  yy, xx = np.mgrid[:patch, :patch] + 0.5 - patch / 2
  patches = np.zeros((n, 2, patch, patch, 4), np.float32)
  for i in range(n):
    for k in range(2):
      a, b = rng.uniform(2.0, patch / 2 - 1, 2)
      t = k * np.pi / 2
      u = (xx * np.cos(t) + yy * np.sin(t)) / a
      v = (-xx * np.sin(t) + yy * np.cos(t)) / b
      patches[i, k, ..., :3] = rng.uniform(0, 1, 3)
      patches[i, k, ..., 3] = np.clip(1.5 - (u ** 2 + v ** 2), 0, 1)
  poses = np.stack([rng.integers(1, GRID[0] - 1, n), rng.integers(1, GRID[1] - 1, n),
                    rng.integers(0, 2, n)], -1).astype(np.int32)
  bg = rng.uniform(0.3, 0.7, (*SIZE, 3)).astype(np.float32)
  return PatchScene(jnp.asarray(bg), jnp.asarray(patches), jnp.asarray(np.array(valid)),
                    jnp.asarray(poses))


@pytest.fixture(scope="module")
def actor():
  state = iql.init(jax.random.PRNGKey(0), CFG)
  return state.actor.params, state.actor.bn


_logits = jax.jit(iql.policy_logits, static_argnames=("config", "mask"))


def test_policy_logits_shape_and_masking(actor):
  params, bn = actor
  scene = blob_scene(0)
  logits = _logits(params, bn, scene, scene.poses, None, CFG)
  assert logits.shape == (3, *GRID, 2)
  valid = validity.valid_actions(scene, scene.poses, grid=GRID)
  assert not bool(valid[2].any())  # the padding slot has no action
  assert int(valid.sum()) > 10
  p = jax.nn.softmax(logits.reshape(-1)).reshape(logits.shape)
  np.testing.assert_array_equal(np.asarray(p)[~np.asarray(valid)], 0.0)
  np.testing.assert_allclose(float(p[valid].sum()), 1.0, rtol=1e-5)
  # The cached per-scene constants give the same logits.
  cache = iql.prepare(params, bn, scene, CFG)
  np.testing.assert_allclose(_logits(params, bn, scene, scene.poses, cache, CFG), logits,
                             rtol=1e-5, atol=1e-5)
  with pytest.raises(iql.PolicyError, match="one state"):
    iql.policy_logits(params, bn, scene, scene.poses[None], None, CFG)


def test_prior_fn_is_batch_independent(actor):
  params, bn = actor
  scenes = [blob_scene(1), blob_scene(2, valid=(True, False, True))]
  batched = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *scenes)
  prior = jax.jit(iql.make_prior_fn(params, bn, CFG, mask=True))
  out = prior(batched, batched.poses)
  assert out.shape == (2, 3, *GRID, 2)
  for b, s in enumerate(scenes):
    one = _logits(params, bn, s, s.poses, None, CFG)
    np.testing.assert_allclose(out[b], one, rtol=1e-4, atol=1e-4)
  assert bool(jnp.all(out[1, 1] == iql.MASKED))  # padded object 1 of the second scene


def test_removed_images_hide_one_object_each():
  scenes = [blob_scene(3), blob_scene(4, valid=(True, True, True))]
  batched = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *scenes)
  removed = jax.jit(iql.removed_images, static_argnames=("grid", "use_map"))
  loop = removed(batched, batched.poses, GRID, use_map=True)
  vmapped = removed(batched, batched.poses, GRID, use_map=False)
  assert loop.shape == (2, 3, *SIZE, 3)
  np.testing.assert_allclose(loop, vmapped, atol=1e-6)
  composite = jax.jit(lambda s, v: dynamics.composite(s, s.poses, v, GRID)[0])
  for b, s in enumerate(scenes):
    for i in range(3):
      np.testing.assert_allclose(loop[b, i], composite(s, jnp.arange(3) != i), atol=1e-6)
  # Hiding the padding object of scene 0 changes nothing: its I_{-o_2} is the full scene.
  np.testing.assert_allclose(loop[0, 2], composite(scenes[0], jnp.ones(3, bool)), atol=1e-6)


def test_removed_images_locate_the_hidden_object():
  """With ``locate``, channel 3 of I_{-o_i} is o_i's own footprint where it stands, and the
  RGB channels are unchanged; a policy with the 4-channel trunk runs on it."""
  scenes = [blob_scene(5), blob_scene(6)]
  batched = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *scenes)
  removed = jax.jit(iql.removed_images, static_argnames=("grid", "use_map", "locate"))
  plain = removed(batched, batched.poses, GRID)
  for use_map in (True, False):
    four = removed(batched, batched.poses, GRID, use_map=use_map, locate=True)
    assert four.shape == (2, 3, *SIZE, 4)
    np.testing.assert_allclose(four[..., :3], plain, atol=1e-6)
    for b, s in enumerate(scenes):
      for i in range(3):
        own = dynamics.occupancy(s, s.poses, jnp.arange(3) == i, GRID)
        np.testing.assert_array_equal(np.asarray(four[b, i, ..., 3]) > 0.5, np.asarray(own))
  assert float(four[0, 0, ..., 3].sum()) > 0  # object 0 is real and visible
  cfg = dataclasses.replace(CFG, locate=True)
  state = iql.init(jax.random.PRNGKey(1), cfg)
  logits = jax.jit(iql.make_prior_fn(state.actor.params, state.actor.bn, cfg))(
      batched, batched.poses)
  assert logits.shape == (2, 3, *GRID, 2) and bool(jnp.all(jnp.isfinite(logits[:, :2])))


def test_load_state_reads_a_config_saved_before_a_field_existed(tmp_path):
  """A checkpoint whose config lacks a field added since (``locate``) loads as its default;
  any real difference is still refused, by name."""
  state = iql.init(jax.random.PRNGKey(0), CFG)
  old = dataclasses.asdict(CFG)
  del old["locate"]
  path = str(tmp_path / iql.CHECKPOINT)
  checkpoint.save(path, jax.device_get(state), old)
  loaded = iql.load_state(path, CFG)
  assert int(loaded.step) == int(state.step)
  assert iql.load_policy(path)[1] == CFG
  with pytest.raises(checkpoint.CheckpointError, match="'lr'"):
    iql.load_state(path, dataclasses.replace(CFG, lr=0.5))


def test_pool_is_the_block_mean():
  x = jnp.arange(2 * 4 * 6 * 3, dtype=jnp.float32).reshape(2, 4, 6, 3)
  ref = np.asarray(x).reshape(2, 2, 2, 3, 2, 3).mean((2, 4))
  np.testing.assert_allclose(iql.pool(x, 2), ref, rtol=1e-6)
  np.testing.assert_array_equal(iql.pool(x, 1), x)
  u8 = jnp.full((4, 4, 3), 255, jnp.uint8)
  np.testing.assert_allclose(iql.pool(u8, 2), 1.0)  # uint8 comes out in [0, 1]


def test_masked_log_softmax():
  logits = jnp.asarray(np.random.default_rng(0).normal(size=(2, 3, 4, 2)), jnp.float32)
  valid = jnp.zeros(logits.shape, bool).at[0, 1].set(True).at[1, 2, 3, 1].set(True)
  lp = iql.masked_log_softmax(logits, valid)
  p = jnp.exp(lp)
  np.testing.assert_allclose(float(p.sum()), 1.0, rtol=1e-6)
  assert float(p[~valid].sum()) == 0.0
  # Relative probabilities of valid actions are the softmax over those logits only.
  ref = jax.nn.log_softmax(logits[valid])
  np.testing.assert_allclose(lp[valid], ref, rtol=1e-5)
  # Nothing valid (a terminal state): uniform, finite.
  none = iql.masked_log_softmax(logits, jnp.zeros(logits.shape, bool))
  np.testing.assert_allclose(none, -np.log(logits.size), rtol=1e-6)


def test_placement_metrics_known_answer():
  n, hg, wg, r = 2, 2, 3, 2
  valid = np.ones((2, n, hg, wg, r), bool)
  valid[:, 1, 0, 0, :] = False  # placement (1, 0, 0) invalid in both states
  valid[1, 0, 1, 2, 0] = False  # only bin 1 of (0, 1, 2) is valid in state 1
  score = np.arange(n * hg * wg, dtype=np.float32).reshape(n, hg, wg)  # higher = likelier
  logits = np.broadcast_to(score[None, ..., None], valid.shape).copy()
  lp = iql.masked_log_softmax(jnp.asarray(logits), jnp.asarray(valid))
  # State 0: demo (1, 1, 2) holds the largest score 11 -> rank 0. State 1: demo (0, 1, 2)
  # has score 5; better valid ones are 7..11 and (1, 0, 1)=7, (1, 0, 2)=8 -> 6 better.
  action = jnp.asarray([[1, 1, 2, 0], [0, 1, 2, 0]], jnp.int32)
  metrics = jax.jit(iql.placement_metrics)(lp, jnp.asarray(valid), action)
  m = {k: np.asarray(v) for k, v in metrics.items()}
  np.testing.assert_array_equal(m["top1"], [True, False])
  np.testing.assert_array_equal(m["top5"], [True, False])
  np.testing.assert_array_equal(m["object_top1"], [True, False])
  np.testing.assert_array_equal(m["demo_valid"], [True, False])  # bin 0 of state 1 invalid
  np.testing.assert_allclose(m["chance_top5"], [5 / 11, 5 / 11])  # 12 placements, 1 invalid
  np.testing.assert_allclose(m["chance_object_top1"], [0.5, 0.5])


def test_config_errors_name_the_field():
  with pytest.raises(iql.PolicyError, match="trunk_stride"):
    iql.IQLConfig(trunk_stride=12)
  with pytest.raises(iql.PolicyError, match="tau"):
    iql.IQLConfig(tau=1.5)
  with pytest.raises(iql.PolicyError, match="unknown key 'gama'"):
    iql.config_from_dict({"gama": 0.9})
  assert iql.config_from_dict(dataclasses.asdict(iql.quick())) == iql.quick()


# --- data caching on synthetic trajectories -----------------------------------------------


class FakeTrajectories(NamedTuple):
  """The fields of ``ttu.Trajectories`` that ``ttu.transitions`` reads."""

  rgb: np.ndarray
  seg: np.ndarray
  scores: np.ndarray
  poses: np.ndarray
  actions: np.ndarray
  num_objects: np.ndarray


def fake_trajectories(n: int = 2, t: int = 3, n_max: int = 3, seed: int = 0):
  """Two coloured bars per frame; each step moves one of them (actions from observe)."""
  rng = np.random.default_rng(seed)
  h, w = SIZE
  rgb = np.full((n, t, h, w, 3), 150, np.uint8)
  seg = np.zeros((n, t, h, w), np.int8)
  actions = np.zeros((n, t - 1, 4), np.int32)
  for i in range(n):
    for k in range(t):
      for o, colour in enumerate(([200, 30, 30], [30, 30, 200])):
        cy, cx = 12 + 24 * o, int(rng.integers(16, 48))
        rgb[i, k, cy - 2:cy + 2, cx - 5:cx + 5] = colour
        seg[i, k, cy - 2:cy + 2, cx - 5:cx + 5] = o + 1
    for k in range(t - 1):
      nxt = perception.observe(rgb[i, k + 1], seg[i, k + 1], n_max, 2, grid=GRID,
                               as_observed=False)
      actions[i, k] = (k % 2, *np.asarray(nxt.poses[k % 2]).tolist())
  scores = np.tile(np.linspace(0, 1, t, dtype=np.float32), (n, 1))
  return FakeTrajectories(rgb, seg, scores, np.zeros((n, t, n_max, 7), np.float32), actions,
                          np.full(n, 2, np.int16))


def test_prepare_data_caches_removed_images_and_transitions():
  traj = fake_trajectories()
  data = iql.prepare_data(traj, CFG, validity=True, progress=False, chunk=3)
  f = 4  # 2 trajectories x (T - 1) transitions
  h, w = SIZE[0] // 2, SIZE[1] // 2  # tiny pools by 2
  assert data.images.shape == (f, 3, h, w, 3) and data.images.dtype == np.uint8
  assert data.scene.shape == (f, h, w, 3)
  assert data.patches.shape == (f, 3, 16, 16, 4)
  assert data.valid.shape == (f, 3, *GRID, 2)
  np.testing.assert_array_equal(data.objects, [[True, True, False]] * f)
  np.testing.assert_array_equal(data.next_frame, [1, 1, 3, 3])  # done frames point at self
  np.testing.assert_array_equal(data.done, [False, True, False, True])
  np.testing.assert_array_equal(data.reward, [0.0, 1.0, 0.0, 1.0])
  np.testing.assert_array_equal(data.action, traj.actions.reshape(-1, 4))
  # Frame 2 (trajectory 1, t = 0): I_{-o_0} is the composite of the pooled scene with
  # object 0 hidden, and close to the full-size composite pooled.
  scene = perception.observe(traj.rgb[1, 0], traj.seg[1, 0], 3, 2, grid=GRID)
  hidden = np.asarray([False, True, True])
  ref = dynamics.composite(iql.pool_scene(scene, 2), scene.poses, hidden, GRID)[0]
  np.testing.assert_allclose(data.images[2, 0] / 255.0, ref, atol=0.5 / 255 + 1e-6)
  full = iql.pool(dynamics.composite(scene, scene.poses, hidden, GRID)[0], 2)
  assert float(jnp.mean(jnp.abs(full - ref))) < 0.02
  np.testing.assert_allclose(data.scene[2] / 255.0, dynamics.composite(
      iql.pool_scene(scene, 2), scene.poses, None, GRID)[0], atol=0.5 / 255 + 1e-6)
  ref_valid = validity.valid_actions(scene, scene.poses, grid=GRID)
  np.testing.assert_array_equal(data.valid[2], ref_valid)
  # A bad action is refused with the transition named.
  bad = traj._replace(actions=traj.actions.copy())
  bad.actions[0, 1, 1] = GRID[0]
  with pytest.raises(iql.PolicyError, match="transition 1"):
    iql.prepare_data(bad, CFG, progress=False)


# --- the training step ----------------------------------------------------------------------


def random_data(f: int = 6, n: int = 3, seed: int = 0) -> iql.OfflineData:
  """Random cached arrays in OfflineData's layout (no dynamics needed)."""
  rng = np.random.default_rng(seed)
  h, w = SIZE[0] // 2, SIZE[1] // 2
  action = np.stack([rng.integers(0, 2, f), rng.integers(0, GRID[0], f),
                     rng.integers(0, GRID[1], f), rng.integers(0, 2, f)], -1).astype(np.int32)
  done = np.arange(f) % 3 == 2
  frame = np.arange(f, dtype=np.int32)
  return iql.OfflineData(
      images=rng.integers(0, 256, (f, n, h, w, 3), np.uint8),
      scene=rng.integers(0, 256, (f, h, w, 3), np.uint8),
      patches=rng.integers(0, 256, (f, n, 16, 16, 4), np.uint8),
      objects=np.tile([True, True, False], (f, 1)),
      valid=rng.uniform(size=(f, n, *GRID, 2)) < 0.7,
      next_frame=np.where(done, frame, frame + 1).astype(np.int32), action=action,
      reward=done.astype(np.float32), done=done)


@pytest.mark.slow  # compiles the whole IQL step (three ResNet-18 gradients): ~1-5 min here
def test_train_step_updates_every_network(tmp_path):
  data = random_data()
  state = iql.init(jax.random.PRNGKey(1), CFG)
  idx = jnp.asarray(iql.batch_indices(CFG.seed, 0, CFG.batch, data.action.shape[0]))
  new, metrics = iql.train_step(state, jax.device_put(data), idx, CFG)
  assert int(new.step) == 1
  assert all(np.isfinite(float(v)) for v in metrics.values())
  assert set(metrics) >= {"v_loss", "q_loss", "actor_loss", "awr_weight"}
  changed = lambda a, b: any(
      not np.array_equal(x, y) for x, y in zip(jax.tree_util.tree_leaves(a),
                                               jax.tree_util.tree_leaves(b)))
  assert changed(new.actor.params, state.actor.params)
  assert changed(new.critic.params, state.critic.params)
  assert changed(new.value.params, state.value.params)
  assert changed(new.actor.bn, state.actor.bn)  # train-mode BN updates running statistics
  # The target moved by exactly one Polyak step towards the new critic.
  online = iql.Network(new.critic.params, new.critic.bn)
  expect = losses.polyak(state.target, online, CFG.target_rate)
  for x, y in zip(jax.tree_util.tree_leaves(new.target), jax.tree_util.tree_leaves(expect)):
    np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-7)
  # The same transitions give the same step (determinism).
  again, _ = iql.train_step(state, jax.device_put(data), idx, CFG)
  for x, y in zip(jax.tree_util.tree_leaves(new), jax.tree_util.tree_leaves(again)):
    np.testing.assert_array_equal(x, y)

  # An interrupted run (2 of its 4 steps checkpointed) resumes to the uninterrupted result.
  key = jax.random.PRNGKey(3)
  straight, _ = iql.fit(CFG, data, None, key, progress=False)
  part = iql.init(key, CFG)
  for step in range(2):
    idx = iql.batch_indices(CFG.seed, step, CFG.batch, data.action.shape[0])
    part, _ = iql.train_step(part, jax.device_put(data), jnp.asarray(idx), CFG)
  resumed_dir = tmp_path / "run"
  resumed_dir.mkdir()
  iql.save_state(str(resumed_dir / iql.CHECKPOINT), part, CFG)
  resumed, _ = iql.fit(CFG, data, str(resumed_dir), key, progress=False)
  assert int(resumed.step) == CFG.steps
  for x, y in zip(jax.tree_util.tree_leaves(straight), jax.tree_util.tree_leaves(resumed)):
    np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)
  with pytest.raises(checkpoint.CheckpointError, match="lr"):
    iql.fit(dataclasses.replace(CFG, lr=0.5), data, str(resumed_dir), key, progress=False)

  net, cfg_loaded = iql.load_policy(str(resumed_dir))
  assert cfg_loaded == CFG
  m = iql.evaluate_policy(net.params, net.bn, data, CFG)
  assert set(m) >= {"top1", "top5", "chance_top5", "object_top1"}
  assert 0.0 <= m["top1"] <= m["top5"] <= 1.0 and m["transitions"] == data.action.shape[0]
