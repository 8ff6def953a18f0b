"""Benchmark of the batched TSMCTS against the sequential reference, in one run.

``run(quick) -> dict`` of flat keys (DESIGN.md, "Benchmark JSON" and "Performance"):
  search.sims_per_s             simulations per second of the batched search (B trees, W leaves)
  search.batched_vs_sequential  its sims/s over the sequential reference's (one leaf, batch-1
                                network calls), same K, same networks
  search.batching_limit         the score network's img/s at the search's batch (2·B·W: leaves
                                and rollout ends) over img/s at batch 1
                                (each over as many calls as its search makes, in one jitted
                                loop)
  search.overhead               search wall time over the time of its network evaluations run
                                alone (same batch size, same number of calls)
  search.reference_overhead     the same for the sequential reference (batch 1)
  search.vs_limit               batched_vs_sequential / batching_limit (target >= 0.9)
  search.dynamics_share         time of the search's dynamics run alone (layers, footprints,
                                composites, validity masks, moves) over the search wall time
  dynamics.states_per_s         composited states per second at 96×128 (``paint_batch``)
and context: search.B / W / K / C / rollout_steps / width, dynamics.ms_per_state_{map,vmap,
gather} (the three composite formulations measured on the same states).

The network is a freshly initialised 1-output ResNet-18 (``tsjax.nn.resnet``, width 32 for
``quick``, 64 otherwise) at 96×128 with the scorer's preprocessing (``tsjax.scorer``); the
prior and rollout policies are uniform. Scenes are synthetic observations (coloured boxes
and ellipses on a table) turned into PatchScenes by ``tsjax.perception.observe``. Every
timing excludes compilation; 3 rounds run every measurement once in turn, and each ratio
is the median over rounds of the ratio within a round (the CPU is shared: load falls on
both sides of a ratio alike). Rates are medians, composite costs minima.
``python -m experiments.benchmarks.search [--quick]`` prints the dict as JSON.
"""

from __future__ import annotations

import functools
import sys
import time

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from experiments.benchmarks import cli
from tsjax import dynamics, mcts, perception, validity
from tsjax.mcts.reference import reference_search

SIZE = (96, 128)
GRID = (12, 16)
PATCH = 64
NUM_OBJECTS = 8
B, W = 16, 4


def synthetic_observation(rng: np.random.Generator, num_objects: int, size=SIZE):
  """(rgb [H, W, 3] uint8, seg [H, W] int16): boxes and ellipses on a table, apart (their
  sizes scale with H: 8-26 px long at 96×128)."""
  h, w = size
  k = h / 96
  rgb = np.full((h, w, 3), 90, np.uint8)
  seg = np.full((h, w), -1, np.int16)
  r0, r1, c0, c1 = validity.workspace_pixels(size)
  table = np.array([150, 120, 90]) + rng.integers(-10, 10, 3)
  shade = np.linspace(-8, 8, c1 - c0 + 1)[None, :, None]
  rgb[r0:r1 + 1, c0:c1 + 1] = np.clip(table + shade + rng.normal(0, 2, (r1 - r0 + 1, c1 - c0 + 1, 3)),
                                      0, 255).astype(np.uint8)[:, :, :]
  seg[r0:r1 + 1, c0:c1 + 1] = 0
  placed = 0
  for _ in range(200):
    if placed == num_objects:
      break
    cy, cx = rng.uniform(r0 + 12 * k, r1 - 12 * k), rng.uniform(c0 + 12 * k, c1 - 12 * k)
    length, width_ = rng.uniform(8, 26) * k, rng.uniform(5, 12) * k
    angle = rng.uniform(0, 180)
    mask = np.zeros((h, w), np.uint8)
    if rng.uniform() < 0.5:
      box = cv2.boxPoints(((cx, cy), (length, width_), angle))
      cv2.fillPoly(mask, [np.round(box).astype(np.int32)], 1)
    else:
      cv2.ellipse(mask, (int(cx), int(cy)), (int(length / 2), int(width_ / 2)), angle, 0, 360, 1, -1)
    grown = cv2.dilate(mask, np.ones((5, 5), np.uint8)).astype(bool)
    if (seg[grown] > 0).any() or (seg[mask.astype(bool)] < 0).any():
      continue
    colour = rng.integers(20, 235, 3)
    rgb[mask.astype(bool)] = colour
    seg[mask.astype(bool)] = placed + 1
    placed += 1
  return rgb, seg


def synthetic_scenes(num: int, seed: int = 0):
  """``num`` PatchScenes with 3..NUM_OBJECTS objects, stacked [num, ...]."""
  rng = np.random.default_rng(seed)
  scenes = []
  for i in range(num):
    rgb, seg = synthetic_observation(rng, 3 + i % (NUM_OBJECTS - 2))
    scenes.append(perception.observe(rgb, seg, NUM_OBJECTS, 2, PATCH, GRID))
  return jax.tree.map(lambda *x: jnp.stack(x), *scenes)


def score_network(width: int):
  """The scorer's Ψθ with a fresh 1-output ResNet-18: ``score_fn(rgb, mask) -> [B]``."""
  from tsjax import scorer
  from tsjax.nn import resnet

  params, state = resnet.init(jax.random.PRNGKey(0), resnet.ResNetConfig(num_outputs=1,
                                                                       width=width))
  return scorer.make_score_fn(params, state)


def _composite_gather(scene, poses):
  """The gather formulation of ``dynamics.composite`` (every pixel reads its layer)."""
  h, w = scene.background.shape[:2]
  n, _, p = scene.patches.shape[:3]
  tops, lefts = dynamics.cell_corners((h, w), GRID, p)
  t, l = jnp.asarray(tops)[poses[:, 0]], jnp.asarray(lefts)[poses[:, 1]]
  u = jnp.arange(h)[None] - t[:, None]
  v = jnp.arange(w)[None] - l[:, None]
  inside = ((u >= 0) & (u < p))[:, :, None] & ((v >= 0) & (v < p))[:, None, :]
  lay = scene.patches[jnp.arange(n)[:, None, None], poses[:, 2][:, None, None],
                      jnp.clip(u, 0, p - 1)[:, :, None], jnp.clip(v, 0, p - 1)[:, None, :]]
  a = lay[..., 3:] * (inside & scene.valid[:, None, None])[..., None]
  rgb, cov = scene.background, jnp.zeros((h, w), bool)
  for k in range(n):
    rgb = a[k] * lay[k, ..., :3] + (1 - a[k]) * rgb
    cov = cov | (a[k, ..., 0] > dynamics.ALPHA_ON)
  return rgb, cov


def _random_poses(key, shape):
  kr, kc, kb = jax.random.split(key, 3)
  return jnp.stack([jax.random.randint(kr, shape, 0, GRID[0]),
                    jax.random.randint(kc, shape, 0, GRID[1]),
                    jax.random.randint(kb, shape, 0, 2)], -1).astype(jnp.int32)


def composite_figures(scenes, repeats: int) -> dict:
  """ms per composited state, three formulations, on the same B·W states."""
  poses = _random_poses(jax.random.PRNGKey(1), (B, W, NUM_OBJECTS))
  lay = jax.vmap(dynamics.layers)(scenes)
  fmap = jax.jit(lambda l, q: dynamics.paint_batch(l, q, GRID, use_map=True))
  fvmap = jax.jit(lambda l, q: dynamics.paint_batch(l, q, GRID, use_map=False))
  fgather = jax.jit(jax.vmap(jax.vmap(_composite_gather, (None, 0))))
  t = _interleaved({"map": lambda: fmap(lay, poses), "vmap": lambda: fvmap(lay, poses),
                    "gather": lambda: fgather(scenes, poses)}, repeats)
  out = {f"dynamics.ms_per_state_{name}": 1e3 * float(v.min()) / (B * W)
         for name, v in t.items()}
  out["dynamics.states_per_s"] = 1e3 / out["dynamics.ms_per_state_map"]
  return out


def dynamics_alone(scenes, config: mcts.SearchConfig):
  """A jitted function doing the search's dynamics work with the search's shapes and
  counts: layers and footprints once, then per step W descents' worth of moves, the
  leaf and rollout-end composites and 1 + (rollout_steps - 1) validity masks."""
  steps = config.num_simulations // config.leaves_per_step
  masks = jax.vmap(jax.vmap(lambda s, f, q: validity.valid_actions(s, q, f, GRID),
                            (None, None, 0)))

  def run(scenes, key):
    lay = jax.vmap(dynamics.layers)(scenes)
    fp = validity.footprints_batch(scenes, GRID)

    def step(t, acc):
      poses = _random_poses(jax.random.fold_in(key, t), (B, W, NUM_OBJECTS))
      total = acc
      for _ in range(max(1, config.rollout_steps)):
        total = total + masks(scenes, fp, poses).sum()
      for _ in range(2 if config.rollout_steps else 1):
        rgb, mask = dynamics.paint_batch(lay, poses, GRID)
        total = total + rgb[..., 0, 0, 0].sum() + mask.sum()
      return total

    return jax.lax.fori_loop(0, steps, step, jnp.float32(0.0))

  return jax.jit(run)


def network_alone(score_fn, calls: int):
  """``calls`` evaluations of ``score_fn`` at the batch of its input in one jitted loop
  (distinct inputs, so that nothing is hoisted out of the loop)."""

  def run(x):
    def body(t, acc):
      rgb = x + t.astype(x.dtype) * 1e-6
      return acc + score_fn(rgb, rgb[..., 0] > 0.5).sum()

    return jax.lax.fori_loop(0, calls, body, jnp.float32(0.0))

  return jax.jit(run)


def _interleaved(fns: dict, rounds: int) -> dict:
  """Wall times [rounds] of each zero-argument ``fn``, over rounds that run every fn once in
  turn, so that load from other processes falls on all of them alike."""
  for fn in fns.values():
    jax.block_until_ready(fn())  # compile and warm up
  times = {name: [] for name in fns}
  for _ in range(rounds):
    for name, fn in fns.items():
      start = time.perf_counter()
      jax.block_until_ready(fn())
      times[name].append(time.perf_counter() - start)
  return {name: np.asarray(v) for name, v in times.items()}


def _ratio(a: np.ndarray, b: np.ndarray) -> float:
  """Median over rounds of a / b, each ratio taken within one round (same load)."""
  return float(np.median(a / b))


def run(quick: bool = False) -> dict:
  width = 32 if quick else 64
  rounds = 3
  config = mcts.SearchConfig(num_simulations=32, num_candidates=16, leaves_per_step=W,
                             rollout_steps=2, max_depth=7, grid=GRID)
  params = mcts.SearchParams(c=1.0, lam=0.3)
  scenes = synthetic_scenes(B)
  score_fn = score_network(width)
  prior = functools.partial(mcts.uniform_prior, grid=GRID)
  key = jax.random.PRNGKey(0)
  calls = config.num_simulations // W  # one network call per step ...
  batch = B * W * (2 if config.rollout_steps else 1)  # ... of the leaves and rollout ends
  out = {"search.B": B, "search.W": W, "search.K": config.num_simulations,
         "search.C": config.num_candidates, "search.rollout_steps": config.rollout_steps,
         "search.width": width, "search.network_calls": calls,
         "search.network_batch": batch}

  x1 = jax.random.uniform(jax.random.PRNGKey(2), (1,) + SIZE + (3,))
  xb = jax.random.uniform(jax.random.PRNGKey(3), (batch,) + SIZE + (3,))
  search = jax.jit(functools.partial(mcts.search, config=config, score_fn=score_fn,
                                     prior_fn=prior))
  net = network_alone(score_fn, calls)  # the batched search's evaluations, alone
  calls1 = config.num_simulations * (2 if config.rollout_steps else 1)
  net1 = network_alone(score_fn, calls1)  # the reference's evaluations (batch 1), alone
  dyn = dynamics_alone(scenes, config)

  one = lambda b: jax.tree.map(lambda x: x[b], scenes)
  ref_scene = iter(range(10 ** 6))

  def reference():  # the sequential baseline on one scene (a different one each round)
    b = next(ref_scene) % B
    return reference_search(one(b), jax.random.fold_in(key, b), params, config, score_fn,
                            prior).visits

  t = _interleaved({
      "search": lambda: search(scenes, key, params),
      "network": lambda: net(xb),
      "dynamics": lambda: dyn(scenes, key),
      "network1": lambda: net1(x1),
      "reference": reference,
  }, rounds)
  # img/s at the search's batch over img/s at batch 1, each over as many calls as its search
  # makes.
  out["search.batching_limit"] = _ratio(t["network1"] / calls1, t["network"] / (calls * batch))
  out["search.sims_per_s"] = B * config.num_simulations / float(np.median(t["search"]))
  out["search.overhead"] = _ratio(t["search"], t["network"])
  out["search.dynamics_share"] = _ratio(t["dynamics"], t["search"])
  out["search.reference_sims_per_s"] = config.num_simulations / float(np.median(t["reference"]))
  out["search.reference_overhead"] = _ratio(t["reference"], t["network1"])
  out["search.batched_vs_sequential"] = _ratio(t["reference"] / config.num_simulations,
                                               t["search"] / (B * config.num_simulations))
  out["search.vs_limit"] = out["search.batched_vs_sequential"] / out["search.batching_limit"]

  out.update(composite_figures(scenes, 3 * rounds))
  return out


def main(argv=None) -> int:
  return cli(run, "search", argv, indent=1)


if __name__ == "__main__":
  sys.exit(main())
