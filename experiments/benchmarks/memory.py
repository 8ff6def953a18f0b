"""Planning memory from XLA's compiled memory analysis (no search is run).

The search's peak temporaries are affine in the number of trees B once its network calls
are chunked (``SearchConfig.max_batch``): a fixed part, the networks' workspace for one
chunk of images, and a part per tree (its tree, candidates, logits, masks, footprints).
Compiling the same search at B and 2·B separates the two.

``run(quick) -> dict`` of flat keys (DESIGN.md, "Benchmark JSON"):
  memory.plan_bytes_per_tree      what one more tree costs: its planning state (the compact
                                  PatchScene as the search receives it) plus its share of
                                  the search's peak temporaries, (temp(2B) − temp(B)) / B,
                                  at 360×480 with the paper preset's networks (ResNet-18
                                  width 64 scorer, ``policy_paper`` prior and rollouts),
                                  ``search_paper`` at K = 256, compact scenes
                                  (``planning_state.compact``), network calls chunked to
                                  ``memory.max_batch`` images
  memory.scene_bytes_per_tree     the planning state alone, per tree
  memory.temp_bytes_per_tree      the temporaries' part per tree alone
  memory.temp_bytes_fixed         the temporaries' fixed part (one chunk's workspace)
  memory.trees_per_80gb           trees searched at once in 80 GB: (80e9 − fixed) / per tree
  memory.float_scene_bytes_per_tree  the planning state as ``perception.observe`` gives it
                                  (float32, the default patch side), per tree
  memory.unchunked_plan_bytes_per_tree  (scene + temporaries) / B at B trees without
                                  chunking: every network call sees all B trees' images
and context: memory.B / K / size / objects / patch / max_batch.

Compiling the paper-size search takes minutes on a CPU; ``quick`` measures it at 96×128
with width-16 networks instead (the keys then describe that setting, ``memory.size`` says
which). The analysis is XLA's for the backend it runs on; a GPU's buffer assignment may
differ somewhat.
"""

from __future__ import annotations

import dataclasses
import functools
import sys

import jax
import numpy as np

from experiments.benchmarks import cli
from experiments.benchmarks.search import synthetic_observation
from tsjax import config as config_lib
from tsjax import mcts, perception, planning_state, policy, scorer
from tsjax.nn import resnet

NUM_OBJECTS = 6  # AgentConfig.max_objects
K = 256
B = 64  # trees searched together (and 2·B, to separate the per-tree part)
DEVICE_BYTES = 80e9  # an 80 GB accelerator
MAX_BATCH = 32  # images per network call when chunked


def networks(size, width: int, policy_config):
  """(score_fn, prior_fn) of freshly initialised networks of the given widths."""
  k1, k2 = jax.random.split(jax.random.PRNGKey(0))
  s_params, s_state = resnet.init(k1, resnet.ResNetConfig(num_outputs=1, width=width))
  score_fn = scorer.make_score_fn(s_params, s_state)
  state = policy.init(k2, policy_config)
  prior_fn = policy.make_prior_fn(state.actor.params, state.actor.bn, policy_config)
  return score_fn, prior_fn


def scenes_of(size, b: int, compact: bool, num_objects: int = NUM_OBJECTS):
  """B perceived synthetic observations at ``size``, stacked (compact or as observed)."""
  rng = np.random.default_rng(0)
  out = []
  for _ in range(b):
    rgb, seg = synthetic_observation(rng, num_objects, size)
    s = perception.observe(rgb, seg, num_objects)
    out.append(planning_state.compact(s) if compact else s)
  return planning_state.stack(out)


def analysis(scenes, search: config_lib.SearchConfig, score_fn, prior_fn) -> dict:
  """Bytes of the compiled batched search over ``scenes``: its arguments and its peak
  temporaries (``Compiled.memory_analysis``)."""
  b = scenes.patches.shape[0]
  fn = jax.jit(functools.partial(mcts.search_trees, config=search, score_fn=score_fn,
                                 prior_fn=prior_fn))
  keys = jax.random.split(jax.random.PRNGKey(0), b)
  plan = config_lib.search_paper()
  params = mcts.SearchParams(c=plan.c, lam=plan.lam)
  m = fn.lower(scenes, keys, params).compile().memory_analysis()
  scene_bytes = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(scenes))
  return {"scene": scene_bytes, "temp": int(m.temp_size_in_bytes),
          "arguments": int(m.argument_size_in_bytes), "output": int(m.output_size_in_bytes)}


def measure(size, width: int, pol, b: int, k: int, max_batch: int, unchunked: bool = True
            ) -> dict:
  """The ``memory.*`` figures of ``search_paper`` at K = ``k`` over B = ``b`` and 2·``b``
  compact scenes at ``size``, with a width-``width`` scorer and the policy ``pol``
  (``unchunked``: also compile the search at B without ``max_batch``, for
  ``memory.unchunked_plan_bytes_per_tree``)."""
  search = config_lib.with_simulations(config_lib.search_paper(), k).search
  score_fn, prior_fn = networks(size, width, pol)
  chunked = dataclasses.replace(search, max_batch=max_batch)
  compact = scenes_of(size, 2 * b, compact=True)
  half = jax.tree.map(lambda x: x[:b], compact)
  full = scenes_of(size, b, compact=False)
  one = analysis(half, chunked, score_fn, prior_fn)
  two = analysis(compact, chunked, score_fn, prior_fn)
  flat = analysis(half, search, score_fn, prior_fn) if unchunked else None
  scene = one["scene"] / b
  temp = max(0.0, (two["temp"] - one["temp"]) / b)
  fixed = max(0.0, one["temp"] - b * temp)
  per_tree = scene + temp
  return {
      "memory.plan_bytes_per_tree": int(round(per_tree)),
      "memory.scene_bytes_per_tree": int(round(scene)),
      "memory.temp_bytes_per_tree": int(round(temp)),
      "memory.temp_bytes_fixed": int(round(fixed)),
      "memory.trees_per_80gb": int((DEVICE_BYTES - fixed) // per_tree),
      "memory.float_scene_bytes_per_tree": int(round(sum(
          x.size * x.dtype.itemsize for x in jax.tree.leaves(full)) / b)),
      "memory.unchunked_plan_bytes_per_tree": (None if flat is None else int(round(
          (flat["scene"] + flat["temp"]) / b))),
      "memory.B": b, "memory.K": k, "memory.size": f"{size[0]}x{size[1]}",
      "memory.objects": NUM_OBJECTS, "memory.patch": int(compact.patches.shape[-2]),
      "memory.max_batch": max_batch,
  }


def run(quick: bool = False) -> dict:
  if quick:
    return measure((96, 128), 16, config_lib.policy_quick(), B, K, MAX_BATCH)
  return measure((360, 480), 64, config_lib.policy_paper(), B, K, MAX_BATCH)


def main(argv=None) -> int:
  return cli(run, "memory", argv, "96×128 and width-16 networks instead of the paper's size")


if __name__ == "__main__":
  sys.exit(main())
