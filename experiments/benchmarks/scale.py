"""What one accelerator does at a preset's scale: ``python -m experiments.bench --preset P``.

``run(quick, preset) -> dict`` of flat keys, measured at the preset's image size with its
networks (``paper``: 360×480, ResNet-18 width 64 scorer, ``policy_paper``, ``search_paper``
at K = 256; ``tiny``: the test preset, so the part runs anywhere in seconds):
  scale.scorer.infer_img_per_s  the scorer's inference images/s at its ``eval_batch``
  scale.scorer.train_img_per_s  its training images/s (``scorer.train_step``: augmentation,
                                forward and backward, Adam) at its ``batch``
  scale.policy.steps_per_s      IQL training steps per second (``policy.train_step`` on a
                                batch of synthetic transitions)
  scale.search.sims_per_s       simulations per second of the batched search (B trees,
                                compact scenes, network calls chunked to ``max_batch``)
  scale.memory.peak_bytes       the device's peak bytes in use over the part (None where the
                                backend does not report it, e.g. on CPU)
  memory.plan_bytes_per_tree    (``experiments.benchmarks.memory``) at the same setting
and context: scale.preset, scale.device, scale.size, scale.search.B / K / max_batch.
Every timing excludes compilation and is the median of its repeats.
"""

from __future__ import annotations

import dataclasses
import functools
import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from experiments.benchmarks import memory
from tsjax import config as config_lib
from tsjax import mcts, perception, policy, scorer
from tsjax.policy import data as policy_data

PRESETS = ("paper", "quick", "tiny")
SEARCH_B = {"paper": 8, "quick": 16, "tiny": 2}
SEARCH_K = {"paper": 256, "quick": 128, "tiny": 8}
MAX_BATCH = {"paper": 64, "quick": 128, "tiny": 8}


def _median_seconds(fn, iters: int, warmup: int = 1) -> float:
  for _ in range(warmup):
    jax.block_until_ready(fn())
  times = []
  for _ in range(iters):
    start = time.perf_counter()
    jax.block_until_ready(fn())
    times.append(time.perf_counter() - start)
  return statistics.median(times)


def _scorer(cfg: config_lib.ScorerConfig, iters: int) -> dict:
  params, state = scorer.init(jax.random.PRNGKey(0), cfg)
  h, w = cfg.size
  rng = np.random.default_rng(0)
  rgb = jnp.asarray(rng.integers(0, 256, (cfg.eval_batch, h, w, 3), np.uint8))
  seg = jnp.asarray(rng.integers(-1, 4, (cfg.eval_batch, h, w), np.int8))
  infer = jax.jit(scorer.make_score_fn(params, state))
  mask = seg > 0
  infer_s = _median_seconds(lambda: infer(rgb, mask), iters)

  ts = scorer.TrainState(params, state, scorer.optimizer().init(params))
  aug = scorer.Augment(cfg.translate_px, cfg.brightness, cfg.color)
  b = cfg.batch
  x = jnp.asarray(rng.integers(0, 256, (b, h, w, 3), np.uint8))
  s = jnp.asarray(rng.integers(-1, 4, (b, h, w), np.int8))
  labels = jnp.linspace(0.0, 1.0, b)
  carry = [ts]

  def one():  # each step's state feeds the next, as in training
    carry[0], loss = scorer.train_step(carry[0], x, s, labels, jax.random.PRNGKey(1),
                                       jnp.float32(cfg.lr), aug)
    return loss

  train_s = _median_seconds(one, iters)
  return {"scale.scorer.infer_img_per_s": cfg.eval_batch / infer_s,
          "scale.scorer.train_img_per_s": b / train_s}


def _policy(pol: config_lib.IQLConfig, size, iters: int, n: int = memory.NUM_OBJECTS) -> dict:
  """IQL training steps per second on one batch of synthetic compact transitions (random
  pixels; what a step costs does not depend on them)."""
  rng = np.random.default_rng(0)
  b, f = pol.batch, pol.downsample
  h, w = size[0] // f, size[1] // f
  side = perception.default_patch_size(size) // f
  hg, wg = pol.grid

  def scenes():
    return policy_data.Scenes(
        background=jnp.asarray(rng.integers(0, 256, (b, h, w, 3), np.uint8)),
        observed=jnp.asarray(rng.integers(0, 256, (b, n, side, side, 4), np.uint8)),
        origin=jnp.asarray(np.stack([rng.integers(0, h - side, (b, n)),
                                     rng.integers(0, w - side, (b, n))], -1), jnp.int32),
        objects=jnp.ones((b, n), bool))

  action = np.stack([rng.integers(0, n, b), rng.integers(0, hg, b), rng.integers(0, wg, b),
                     rng.integers(0, pol.num_bins, b)], -1).astype(np.int32)
  batch = policy_data.SceneBatch(
      scenes=scenes(), next_scenes=scenes(),
      patches=jnp.asarray(rng.integers(0, 256, (b, n, pol.patch_size, pol.patch_size, 4),
                                       np.uint8)),
      action=jnp.asarray(action), reward=jnp.zeros((b,), jnp.float32),
      done=jnp.zeros((b,), bool))
  step = jax.jit(policy.train_step, static_argnames="config")
  carry = [policy.init(jax.random.PRNGKey(0), pol)]

  def one():
    carry[0], metrics = step(carry[0], batch, pol)
    return metrics

  return {"scale.policy.steps_per_s": 1.0 / _median_seconds(one, iters),
          "scale.policy.batch": b}


def _search(preset: str, size, width: int, pol: config_lib.IQLConfig, iters: int) -> dict:
  b, k, max_batch = SEARCH_B[preset], SEARCH_K[preset], MAX_BATCH[preset]
  search = config_lib.with_simulations(config_lib.search_paper(), k).search
  search = dataclasses.replace(search, max_batch=max_batch)
  score_fn, prior_fn = memory.networks(size, width, pol)
  scenes = memory.scenes_of(size, b, compact=True)
  fn = jax.jit(functools.partial(mcts.search_trees, config=search, score_fn=score_fn,
                                 prior_fn=prior_fn))
  keys = jax.random.split(jax.random.PRNGKey(0), b)
  plan = config_lib.search_paper()
  params = mcts.SearchParams(c=plan.c, lam=plan.lam)
  seconds = _median_seconds(lambda: fn(scenes, keys, params).action, iters)
  return {"scale.search.sims_per_s": b * k / seconds, "scale.search.B": b,
          "scale.search.K": k, "scale.search.max_batch": max_batch}


def _peak_bytes():
  stats = jax.devices()[0].memory_stats() or {}
  return stats.get("peak_bytes_in_use")


def run(quick: bool = False, preset: str = "paper") -> dict:
  if preset not in PRESETS:
    raise ValueError(f"scale: unknown preset {preset!r} (known: {', '.join(PRESETS)})")
  train = config_lib.preset(preset)
  pol = config_lib.policy_preset(preset)
  iters = 2 if quick else 5
  out = {"scale.preset": preset, "scale.device": jax.devices()[0].device_kind,
         "scale.size": f"{train.scorer.size[0]}x{train.scorer.size[1]}"}
  out.update(_scorer(train.scorer, iters))
  out.update(_policy(pol, train.scorer.size, iters))
  out.update(_search(preset, train.scorer.size, train.scorer.width, pol, iters))
  # B at least one chunk of trees, so that 2·B separates the per-tree part (memory.py)
  out.update(memory.measure(train.scorer.size, train.scorer.width, pol,
                            max(SEARCH_B[preset], MAX_BATCH[preset]),
                            SEARCH_K[preset], MAX_BATCH[preset]))
  out["scale.memory.peak_bytes"] = _peak_bytes()
  return out


def main(argv=None) -> int:
  import argparse
  import json
  parser = argparse.ArgumentParser(prog="python -m experiments.benchmarks.scale")
  parser.add_argument("--preset", default="paper", choices=PRESETS)
  parser.add_argument("--quick", action="store_true")
  args = parser.parse_args(argv)
  print(json.dumps(run(args.quick, args.preset), sort_keys=True, indent=1))
  return 0


if __name__ == "__main__":
  sys.exit(main())
