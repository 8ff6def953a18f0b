"""The batched search on tiny problems whose answers are known (32×48 images, 6×8 grid)."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tsjax import dynamics, mcts, validity
from tsjax.mcts.reference import reference_search
from tsjax.mcts.candidates import action_masks
from tsjax.mcts.search import over_trees
from tsjax.types import ROOT, PatchScene

SIZE, GRID, P = (32, 48), (6, 8), 12
TARGET = (1, 2, 5, 1)  # object 1 at cell (2, 5), rotation bin 1


def make_scene(seed, n=3, valid=None, r=2, scale=1.0):
  """Soft-edged blobs of one colour each over a random table (as in test_dynamics)."""
  rng = np.random.default_rng(seed)
  h, w = SIZE
  bg = rng.uniform(0.3, 0.7, (h, w, 3)).astype(np.float32)
  yy, xx = np.mgrid[:P, :P] + 0.5 - P / 2
  patches = np.zeros((n, r, P, P, 4), np.float32)
  for i in range(n):
    colour = np.eye(3)[i % 3] * 0.9 + 0.05
    a, b = rng.uniform(2.0, 4.5) * scale, rng.uniform(1.5, 2.5) * scale
    for k in range(r):
      t = k * np.pi / r
      u = (xx * np.cos(t) + yy * np.sin(t)) / a
      v = (-xx * np.sin(t) + yy * np.cos(t)) / b
      patches[i, k, ..., :3] = colour
      patches[i, k, ..., 3] = np.clip(1.5 - (u ** 2 + v ** 2), 0, 1)
  valid = np.ones(n, bool) if valid is None else np.asarray(valid)
  # Objects start on distinct, well separated cells.
  cells = [(0, 1), (4, 6), (5, 2), (1, 7)]
  poses = np.array([cells[i] + (i % r,) for i in range(n)], np.int32)
  return PatchScene(jnp.asarray(bg), jnp.asarray(patches), jnp.asarray(valid), jnp.asarray(poses))


def stack(scenes):
  return jax.tree.map(lambda *x: jnp.stack(x), *scenes)


def target_score(scene, target=TARGET):
  """Ψ = share of the target footprint covered by pixels of the target object's colour."""
  o, i, j, r = target
  poses = scene.poses.at[o].set(jnp.array([i, j, r]))
  only = jnp.arange(scene.valid.shape[0]) == o
  region = dynamics.occupancy(scene, poses, only, grid=GRID).astype(jnp.float32)
  colour = scene.patches[o, r, P // 2, P // 2, :3]

  def score_fn(rgb, mask):
    hit = jnp.all(jnp.abs(rgb - colour) < 0.02, -1) & mask
    return (hit * region).sum((1, 2)) / region.sum()

  return score_fn


def counting_score(rgb, mask):
  """A state-dependent score with exact arithmetic (integer pixel counts), so batched and
  sequential evaluations agree bit for bit."""
  del rgb
  h = jnp.arange(SIZE[0])[:, None]
  wgt = (h % 5 + 1) * (jnp.arange(SIZE[1])[None, :] % 7 + 1)
  return (mask * wgt).sum((1, 2)).astype(jnp.float32) / 4096.0


def hashed_prior(scenes, poses):
  """Deterministic, state-dependent logits without ties."""
  n, r = scenes.patches.shape[1:3]
  a = jnp.arange(n * GRID[0] * GRID[1] * r, dtype=jnp.float32)
  s = (poses * jnp.array([3, 5, 7])).sum((1, 2)).astype(jnp.float32)
  logits = jnp.sin(a[None] * 1.37 + s[:, None] * 0.71) * 3.0
  return logits.reshape((poses.shape[0], n) + GRID + (r,))


def crowding_prior(scenes, poses):
  """Deterministic logits that favour cells next to object 0: many moves collide."""
  n, r = scenes.patches.shape[1:3]
  i = jnp.arange(GRID[0])[:, None] - poses[:, 0, 0][:, None, None]
  j = jnp.arange(GRID[1])[None, :] - poses[:, 0, 1][:, None, None]
  near = -(i ** 2 + j ** 2).astype(jnp.float32)  # [B, Hg, Wg]
  obj = jnp.arange(n, dtype=jnp.float32)[None, :, None, None, None] * 0.01
  return near[:, None, :, :, None] - obj + jnp.zeros((1, n) + GRID + (r,))


uniform = functools.partial(mcts.uniform_prior, grid=GRID)


FAST_COMPILE = {"xla_backend_optimization_level": 0}  # tests: compile time over speed


@functools.lru_cache(maxsize=None)
def jitted(config, score_fn, prior_fn):
  return jax.jit(functools.partial(mcts.search, config=config, score_fn=score_fn,
                                   prior_fn=prior_fn), compiler_options=FAST_COMPILE)


DET = mcts.SearchConfig(num_simulations=24, num_candidates=3, leaves_per_step=1,
                        rollout_steps=2, max_depth=3, deterministic=True, grid=GRID)
RANDOM = mcts.SearchConfig(num_simulations=24, num_candidates=6, leaves_per_step=4,
                           rollout_steps=1, max_depth=3, grid=GRID)
PARAMS = mcts.SearchParams(c=0.3, lam=0.3)


def favour_object(obj):
  """Logits that put every action of object ``obj`` before all others."""
  def prior(scenes, poses):
    n, r = scenes.patches.shape[1:3]
    logits = jnp.where(jnp.arange(n) == obj, 50.0, 0.0)[None, :, None, None, None]
    return jnp.broadcast_to(logits, (poses.shape[0], n) + GRID + (r,))
  return prior


FAVOUR_TARGET = favour_object(TARGET[0])


def test_finds_the_rewarded_move():
  """A bandit (depth 1, λ = 0): Ψ is 1 only with object 1 at cell (2, 5) in bin 1; the C
  candidates hold every valid move of object 1."""
  scene = make_scene(0)
  score_fn = target_score(scene)
  config = mcts.SearchConfig(num_simulations=128, num_candidates=100, leaves_per_step=4,
                             rollout_steps=0, max_depth=1, grid=GRID)
  out = jitted(config, score_fn, FAVOUR_TARGET)(stack([scene, scene]), jax.random.PRNGKey(0),
                                                mcts.SearchParams(c=0.1, lam=0.0))
  np.testing.assert_array_equal(np.asarray(out.action), [TARGET, TARGET])
  assert int(out.visits.sum()) == 2 * 128
  assert (np.asarray(out.visits).max(-1) >= 10).all()  # it concentrates there, not just ties


def test_scored_root_finds_the_move_the_prior_ranks_low():
  """With C = 3 deterministic candidates the prior offers object 1's first three cells
  only; ``root_samples`` = 96 draws all of object 1's moves, scores their successors, and
  keeps the three best, the rewarded move first."""
  scene = make_scene(0)
  score_fn = target_score(scene)
  plain = mcts.SearchConfig(num_simulations=12, num_candidates=3, rollout_steps=0,
                            max_depth=1, deterministic=True, grid=GRID)
  wide = dataclasses.replace(plain, root_samples=96)
  key, params = jax.random.PRNGKey(0), mcts.SearchParams(c=0.1, lam=0.0)
  out = jitted(plain, score_fn, FAVOUR_TARGET)(stack([scene]), key, params)
  assert tuple(np.asarray(out.action)[0]) != TARGET
  out = jitted(wide, score_fn, FAVOUR_TARGET)(stack([scene]), key, params)
  assert tuple(np.asarray(out.action)[0]) == TARGET
  root = np.asarray(out.tree.child_action)[0, ROOT]
  assert tuple(root[0]) == TARGET and (root[:, 0] == TARGET[0]).all()
  # Best first: Ψ of the root's children in candidate order does not increase.
  def psi(action):
    rgb, mask = dynamics.composite(scene, dynamics.apply(None, scene.poses, action), None, GRID)
    return float(score_fn(rgb[None], mask[None])[0])

  psi = [psi(a) for a in root]
  assert psi[0] >= psi[1] >= psi[2] and psi[0] > psi[2]


def test_matches_sequential_reference():
  scenes = [make_scene(1), make_scene(2, valid=[True, False, True])]
  out = jitted(DET, counting_score, hashed_prior)(stack(scenes), jax.random.PRNGKey(0), PARAMS)
  for b, scene in enumerate(scenes):
    ref = reference_search(scene, jax.random.PRNGKey(1), PARAMS, DET, counting_score,
                           hashed_prior)
    np.testing.assert_array_equal(np.asarray(out.visits[b]), ref.visits)
    np.testing.assert_array_equal(np.asarray(out.tree.child_visits[b]), ref.tree["child_visits"])
    np.testing.assert_array_equal(np.asarray(out.tree.child_index[b]), ref.tree["child_index"])
    np.testing.assert_array_equal(np.asarray(out.tree.poses[b]), ref.tree["poses"])
    np.testing.assert_allclose(np.asarray(out.tree.child_value_sum[b]),
                               ref.tree["child_value_sum"], rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(out.action[b]), ref.action)
    assert ref.tree["depth"].max() == DET.max_depth  # the tree is not just a bandit


def test_batch_independence():
  """Scenes with different numbers of valid objects searched together equal one-scene
  searches (deterministic W = 1, and random with W = 4: tree b draws from key split b)."""
  scenes = [make_scene(3), make_scene(5, valid=[False, True, False])]
  f = jitted(DET, counting_score, hashed_prior)
  out = f(stack(scenes), jax.random.PRNGKey(0), PARAMS)
  g = jitted(RANDOM, counting_score, uniform)
  out_r = g(stack(scenes), jax.random.PRNGKey(4), PARAMS)
  for b, scene in enumerate(scenes):
    one = f(stack([scene] * 2), jax.random.PRNGKey(0), PARAMS)
    one_r = g(stack([scene] * 2), jax.random.PRNGKey(4), PARAMS)
    for name in ("child_visits", "child_value_sum", "child_index", "poses", "value"):
      np.testing.assert_array_equal(np.asarray(getattr(out.tree, name)[b]),
                                    np.asarray(getattr(one.tree, name)[b]), err_msg=name)
      np.testing.assert_array_equal(np.asarray(getattr(out_r.tree, name)[b]),
                                    np.asarray(getattr(one_r.tree, name)[b]), err_msg=name)


def test_candidates_and_moves_are_valid():
  """Random mode: every candidate of every node is a valid action of that node's state."""
  scene = make_scene(6)
  out = jitted(RANDOM, counting_score, uniform)(stack([scene, scene]), jax.random.PRNGKey(3),
                                                PARAMS)
  fp = validity.footprints(scene, GRID)
  valid_of = jax.jit(jax.vmap(lambda q: validity.valid_actions(scene, q, fp, GRID)))
  t = jax.tree.map(np.asarray, out.tree)
  for b in range(2):
    used = np.nonzero((t.parent[b] >= 0) | (np.arange(t.parent.shape[1]) == ROOT))[0]
    masks = np.asarray(valid_of(jnp.asarray(t.poses[b, used])))
    for k, node in enumerate(used):
      for a, ok in zip(t.child_action[b, node], t.child_valid[b, node]):
        if ok:
          assert masks[k][tuple(a)], (node, a)
    o, i, j, r = np.asarray(out.action[b])
    assert masks[0][o, i, j, r]
  assert t.child_valid[:, ROOT].all()  # C distinct candidates were drawn
  assert (t.visits[:, ROOT] == 24).all()


def test_terminal_root_and_no_nans():
  """A root without a valid action: no move, and no NaN anywhere (jax.debug_nans)."""
  scene = make_scene(7, valid=[False, False, False])
  with jax.debug_nans(True):
    out = jitted(DET, counting_score, hashed_prior)(stack([scene, make_scene(8)]),
                                                    jax.random.PRNGKey(0), PARAMS)
    np.testing.assert_array_equal(np.asarray(out.action[0]), [mcts.NO_ACTION] * 4)
    assert np.asarray(out.action[1]).min() >= 0
    assert np.isfinite(np.asarray(out.tree.child_value_sum)).all()
  ref = reference_search(scene, jax.random.PRNGKey(0), PARAMS, DET, counting_score,
                         hashed_prior)
  np.testing.assert_array_equal(ref.action, [mcts.NO_ACTION] * 4)
  assert ref.evaluations == 0 and ref.tree["visits"][ROOT] == DET.num_simulations


def test_zero_visit_arithmetic_has_no_nan():
  with jax.debug_nans(True):
    u = mcts.uct(jnp.zeros(3), jnp.zeros(3, jnp.int32), jnp.int32(0), jnp.float32(1.0))
    assert np.isfinite(np.asarray(u)).all()


def test_sweep_over_c_and_lambda_is_one_vmapped_call():
  """One vmapped call over (c, λ) equals the sequential reference at each setting; with
  the published rule that collisions are terminal (value 0)."""
  config = dataclasses.replace(DET, terminal_on_collision=True, num_candidates=4)
  scenes = [make_scene(9, scale=1.5), make_scene(1, valid=[True, True, False], scale=1.5)]
  f = functools.partial(mcts.search, config=config, score_fn=counting_score,
                        prior_fn=crowding_prior)
  cs, lams = jnp.array([0.05, 2.0]), jnp.array([0.0, 0.6])
  swept = jax.jit(jax.vmap(lambda c, l: f(stack(scenes), jax.random.PRNGKey(0),
                                          mcts.SearchParams(c, l)).tree),
                  compiler_options=FAST_COMPILE)(cs, lams)
  collided = 0
  for k in range(2):
    for b, scene in enumerate(scenes):
      ref = reference_search(scene, jax.random.PRNGKey(0), mcts.SearchParams(cs[k], lams[k]),
                             config, counting_score, crowding_prior)
      np.testing.assert_array_equal(np.asarray(swept.child_visits[k, b]), ref.tree["child_visits"])
      np.testing.assert_allclose(np.asarray(swept.child_value_sum[k, b]),
                                 ref.tree["child_value_sum"], rtol=1e-6)
      made = ref.tree["parent"] >= 0
      hit = ref.tree["child_collision"][ref.tree["parent"][made], ref.tree["parent_candidate"][made]]
      collided += hit.sum()
  assert collided > 0  # the collision rule was exercised
  assert not np.array_equal(np.asarray(swept.child_visits[0]), np.asarray(swept.child_visits[1]))


def test_with_lambda_zero_the_rollout_changes_nothing():
  """λ = 0 gives z no weight, so a search without rollouts (``rollout_steps=0``, half the
  images per step) builds the same tree (exact scores: the same to the last bit). ξ sits
  inside counting_score's range, so z does vary: with λ = 0.3 the trees differ."""
  scenes = stack([make_scene(1), make_scene(2)])
  rolled = dataclasses.replace(RANDOM, xi=0.115)
  unrolled = dataclasses.replace(rolled, rollout_steps=0)

  def both(lam):
    params = mcts.SearchParams(c=0.3, lam=lam)
    return (jitted(rolled, counting_score, hashed_prior)(scenes, jax.random.PRNGKey(4), params),
            jitted(unrolled, counting_score, hashed_prior)(scenes, jax.random.PRNGKey(4), params))

  a, b = both(0.0)
  for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
    np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
  a, b = both(0.3)
  assert not np.array_equal(np.asarray(a.tree.value), np.asarray(b.tree.value))


def test_max_final_move_matches_sequential_reference():
  config = dataclasses.replace(DET, final_move="max")
  scenes = [make_scene(1), make_scene(2, valid=[True, False, True])]
  out = jitted(config, counting_score, hashed_prior)(stack(scenes), jax.random.PRNGKey(0),
                                                     PARAMS)
  best = np.asarray(mcts.subtree_max(out.tree))
  for b, scene in enumerate(scenes):
    ref = reference_search(scene, jax.random.PRNGKey(1), PARAMS, config, counting_score,
                           hashed_prior)
    np.testing.assert_array_equal(np.asarray(out.action[b]), ref.action)
    t = jax.tree.map(lambda x: np.asarray(x[b]), out.tree)
    # The root's subtree is the whole tree, and the move leads into the subtree holding it.
    np.testing.assert_allclose(best[b, ROOT], t.value[1:][t.parent[1:] >= 0].max(), rtol=1e-6)
    played = np.nonzero((t.child_action[ROOT] == np.asarray(out.action[b])).all(-1))[0][0]
    assert best[b, t.child_index[ROOT, played]] == best[b, ROOT]


def test_bad_config_is_a_clear_error():
  scene = make_scene(0)
  with pytest.raises(mcts.SearchConfigError, match="leaves_per_step"):
    mcts.search(stack([scene]), jax.random.PRNGKey(0), PARAMS,
                mcts.SearchConfig(num_simulations=5, leaves_per_step=2, grid=GRID),
                counting_score, uniform)
  with pytest.raises(mcts.SearchConfigError, match="root_samples=8"):
    mcts.search(stack([scene]), jax.random.PRNGKey(0), PARAMS,
                mcts.SearchConfig(num_candidates=8, root_samples=8, grid=GRID),
                counting_score, uniform)
  with pytest.raises(mcts.SearchConfigError, match="final_move"):
    mcts.search(stack([scene]), jax.random.PRNGKey(0), PARAMS,
                mcts.SearchConfig(final_move="best", grid=GRID), counting_score, uniform)


def test_no_noop_masks_exactly_each_objects_own_pose_and_the_tree_never_plays_one():
  scene = make_scene(6)
  fp = validity.footprints(scene, GRID)
  keep, _ = action_masks(scene, fp, scene.poses, GRID)
  drop, _ = action_masks(scene, fp, scene.poses, GRID, allow_noop=False)
  keep, drop = np.asarray(keep), np.asarray(drop)
  own = np.zeros_like(keep)
  for n, (i, j, r) in enumerate(np.asarray(scene.poses)):
    own[n, i, j, r] = True
  assert keep[own].any() and not drop[own].any()  # own poses that were valid are not now
  np.testing.assert_array_equal(drop, keep & ~own)
  config = dataclasses.replace(RANDOM, allow_noop=False)
  out = jitted(config, counting_score, uniform)(stack([scene, scene]), jax.random.PRNGKey(3),
                                                PARAMS)
  t = jax.tree.map(np.asarray, out.tree)
  for b in range(2):
    for node in np.nonzero(t.child_valid[b].any(-1))[0]:
      for a, ok in zip(t.child_action[b, node], t.child_valid[b, node]):
        assert not ok or tuple(t.poses[b, node, a[0]]) != tuple(a[1:]), (node, a)


@pytest.mark.parametrize("max_batch", [1, 5, 8])
def test_network_calls_chunked_by_max_batch_play_the_same_search(max_batch):
  """``max_batch`` splits every network call into chunks of whole trees (leaves, rollouts,
  root samples, the policy's N images a state) without changing any tree."""
  scenes = stack([make_scene(s, n=3) for s in range(3)])
  key = jax.random.PRNGKey(7)
  base = dataclasses.replace(RANDOM, root_samples=12)
  want = jitted(base, counting_score, hashed_prior)(scenes, key, PARAMS)
  got = jitted(dataclasses.replace(base, max_batch=max_batch), counting_score, hashed_prior)(
      scenes, key, PARAMS)
  for a, b in zip(jax.tree.leaves(want), jax.tree.leaves(got)):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_over_trees_counts_images_per_chunk():
  calls = []

  def fn(x):
    calls.append(x.shape[0])
    return x * 2

  xs = jnp.arange(10.0)
  np.testing.assert_array_equal(np.asarray(over_trees(fn, xs, 3, 7)),
                                np.arange(10.0) * 2)
  assert calls == [2]  # traced once inside lax.map: 7 // 3 = 2 trees a call
  calls.clear()
  over_trees(fn, xs, 3, 0)
  assert calls == [10]


@pytest.mark.parametrize("root_samples", [0, 12])
def test_per_tree_budgets_and_candidates_play_as_their_own_config(root_samples):
  """Trees of one batch, each with its own K_b, C_b, c and λ inside a tree preallocated
  for the largest (``SearchParams`` with [B] fields), equal searches of those settings
  alone with the same key: the first K_b + 1 nodes and C_b candidates are theirs, the
  rest unused."""
  big = dataclasses.replace(RANDOM, num_simulations=16, num_candidates=6,
                            root_samples=root_samples)
  budgets, cands = (8, 16, 4), (3, 6, 2)
  cs, lams = (0.3, 2.0, 0.05), (0.3, 0.0, 1.0)
  scenes = [make_scene(s, n=3) for s in range(3)]
  keys = jax.random.split(jax.random.PRNGKey(11), 3)
  run = lambda cfg: jax.jit(functools.partial(
      mcts.search_trees, config=cfg, score_fn=counting_score, prior_fn=hashed_prior),
      compiler_options=FAST_COMPILE)
  params = mcts.SearchParams(jnp.asarray(cs), jnp.asarray(lams), jnp.asarray(budgets),
                             jnp.asarray(cands))
  out = run(big)(stack(scenes), keys, params)
  for b, scene in enumerate(scenes):
    k, c = budgets[b], cands[b]
    alone = run(dataclasses.replace(big, num_simulations=k, num_candidates=c))(
        stack([scene]), keys[b:b + 1], mcts.SearchParams(cs[b], lams[b]))
    assert np.asarray(out.action[b]).tolist() == np.asarray(alone.action[0]).tolist()
    got = jax.tree.map(lambda x: np.asarray(x[b]), out.tree)
    want = jax.tree.map(lambda x: np.asarray(x[0]), alone.tree)
    for name in ("child_visits", "child_value_sum", "child_index", "child_action",
                 "child_valid"):
      np.testing.assert_array_equal(getattr(got, name)[:k + 1, :c], getattr(want, name),
                                    err_msg=name)
      assert not got.child_valid[:, c:].any()
    for name in ("poses", "value", "parent", "visits", "depth"):
      np.testing.assert_array_equal(getattr(got, name)[:k + 1], getattr(want, name),
                                    err_msg=name)
    assert (got.parent[k + 1:] == mcts.NO_PARENT).all() and (got.visits[k + 1:] == 0).all()
  assert len({tuple(np.asarray(out.tree.child_visits[b, 0])) for b in range(3)}) > 1
