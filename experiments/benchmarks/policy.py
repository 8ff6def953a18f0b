"""Benchmark of the tidying policy pi_rho (``tsjax.policy``): full policy evaluations per second.

``run(quick) -> dict`` of flat keys (DESIGN.md, "Benchmark JSON"):
  policy.states_per_s           states per second at the search's batch (B·W = 64 states of
                                N = 8 objects, 96×128): the search's ``prior_fn``
                                (``prior.make_prior_fn``: I_{-o_i} composites, trunk, patch
                                encoder, head, padding masked; the search masks validity)
  policy.states_per_s_batch1    the same at batch 1 (one state, its 8 objects in one batch)
  policy.cached.states_per_s    at batch 64 with the object features precomputed
                                (``prior.prepare``: they depend on the patches only, so a
                                search can compute them once per root)
  policy.masked.states_per_s    at batch 64 with ``mask=True`` (footprint tables and validity
                                recomputed on every call)
  policy.composite_share        time of the I_{-o_i} composites (of the pooled PatchScene)
                                alone / the time of policy.states_per_s
  policy.composite_vmap_vs_loop  composite time as a vmap (scatters) over the CPU
                                ``fori_loop`` of in-place pastes that ``removed_images`` uses
  policy.full_res.states_per_s  the unpooled stride-8 trunk at 96×128 (trunk_stride 8,
                                downsample 1), batch 64
and context: policy.batch, policy.objects, policy.width, policy.trunk.
The actor is a freshly initialised quick-preset network (``policy_quick()``: width 16, trunk
on the 48×64-pooled image, stride 4). Scenes are the search benchmark's synthetic
observations. Every timing excludes compilation and is the minimum over repeats (the CPU
is shared). ``python -m experiments.benchmarks.policy [--quick]`` prints the dict as JSON.
"""

from __future__ import annotations

import dataclasses
import sys
import time

import jax

from experiments.benchmarks import cli
from experiments.benchmarks.search import B, NUM_OBJECTS, W, synthetic_scenes
from tsjax.config import policy_quick
from tsjax.policy import iql, prior

BATCH = B * W  # states per policy call in the search (B trees x W leaves)


def _min_time(fn, args, repeats: int) -> float:
  jax.block_until_ready(fn(*args))  # compile
  best = float("inf")
  for _ in range(repeats):
    start = time.perf_counter()
    jax.block_until_ready(fn(*args))
    best = min(best, time.perf_counter() - start)
  return best


def _take(scenes, n: int):
  return jax.tree_util.tree_map(lambda x: x[:n], scenes)


def run(quick: bool = False) -> dict:
  repeats = 2 if quick else 5
  config = policy_quick()
  state = iql.init(jax.random.PRNGKey(0), config)
  params, bn = state.actor.params, state.actor.bn
  scenes = synthetic_scenes(BATCH)
  poses = scenes.poses
  out = {"policy.batch": BATCH, "policy.objects": NUM_OBJECTS, "policy.width": config.width,
         "policy.trunk": f"stride {config.trunk_stride} on 1/{config.downsample} pooled"}

  prior_fn = jax.jit(prior.make_prior_fn(params, bn, config))
  t_full = _min_time(prior_fn, (scenes, poses), repeats)
  out["policy.states_per_s"] = BATCH / t_full
  one = _take(scenes, 1)
  out["policy.states_per_s_batch1"] = 1 / _min_time(prior_fn, (one, poses[:1]), repeats * 4)

  feats = jax.jit(jax.vmap(lambda s: prior.prepare(params, bn, s, config, False).features))(
      scenes)
  cached = jax.jit(lambda s, q, f: prior.batch_logits(params, bn, s, q, f, config))
  out["policy.cached.states_per_s"] = BATCH / _min_time(cached, (scenes, poses, feats),
                                                        repeats)
  pooled = prior.pool_scene(scenes, config.downsample)  # what the policy composites
  composites = jax.jit(lambda s, q: prior.removed_images(s, q, config.grid))
  out["policy.composite_share"] = _min_time(composites, (pooled, poses), repeats) / t_full
  vmapped = jax.jit(lambda s, q: prior.removed_images(s, q, config.grid, use_map=False))
  out["policy.composite_vmap_vs_loop"] = (_min_time(vmapped, (pooled, poses), repeats)
                                          / (out["policy.composite_share"] * t_full))
  if not quick:
    masked = jax.jit(prior.make_prior_fn(params, bn, config, mask=True))
    out["policy.masked.states_per_s"] = BATCH / _min_time(masked, (scenes, poses), repeats)
    full_cfg = dataclasses.replace(config, downsample=1, trunk_stride=8)
    full_state = iql.init(jax.random.PRNGKey(0), full_cfg)
    full = jax.jit(prior.make_prior_fn(full_state.actor.params, full_state.actor.bn, full_cfg))
    out["policy.full_res.states_per_s"] = BATCH / _min_time(full, (scenes, poses), repeats)
  return out


def main(argv=None) -> int:
  return cli(run, "policy", argv, "fewer repeats, fewer variants")


if __name__ == "__main__":
  sys.exit(main())
