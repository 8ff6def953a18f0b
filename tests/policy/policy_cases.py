"""Shared cases of the policy tests: a tiny config, synthetic PatchScenes, trajectories, a
dataset folder of them and random batches (imported by the tests in this folder)."""

from __future__ import annotations

import dataclasses
import json
import os
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import config as config_lib
from tsjax import perception
from tsjax.data import schema, shards
from tsjax.policy import data as data_lib
from tsjax.policy import iql
from tsjax.policy.data import SceneBatch
from tsjax.types import PatchScene

SIZE = (48, 64)
GRID = (6, 8)
CFG = dataclasses.replace(config_lib.policy_tiny(), grid=GRID, patch_size=16)
# Four trajectories of T = 3 in two shards; trajectories 0-2 train (one environment), 3 val.
# With judge_every = 2 the judge takes training rank 1: main = trajectories 0 and 2.
SPLIT = [0, 0, 0, 1]
MAIN = [0, 2]

train_step = jax.jit(iql.train_step, static_argnames="config")  # as ``train.fit`` runs it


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


class FakeTrajectories(NamedTuple):
  """The fields of ``store.Trajectories`` that ``store.transitions`` reads."""

  rgb: np.ndarray
  seg: np.ndarray
  scores: np.ndarray
  poses: np.ndarray
  actions: np.ndarray
  num_objects: np.ndarray


def fake_trajectories(n: int = 2, t: int = 3, n_max: int = 3, seed: int = 0,
                      varied: bool = False):
  """Two coloured bars per frame; each step moves one of them (actions from observe).

  The bars are a red 4×10 and a blue one in every trajectory, or with ``varied`` each
  trajectory's own two colours and sizes (2a × 2b, a in 2..4, b in 3..6): batches of the
  moved objects' patches then hold different objects, not copies of two.
  """
  rng = np.random.default_rng(seed)
  h, w = SIZE
  rgb = np.full((n, t, h, w, 3), 150, np.uint8)
  seg = np.zeros((n, t, h, w), np.int8)
  actions = np.zeros((n, t - 1, 4), np.int32)
  for i in range(n):
    colours, halves = ([200, 30, 30], [30, 30, 200]), ((2, 5), (2, 5))
    if varied:
      colours = tuple(rng.integers(0, 256, 3) for _ in range(2))
      halves = tuple((int(rng.integers(2, 5)), int(rng.integers(3, 7))) for _ in range(2))
    for k in range(t):
      for o, (colour, (a, b)) in enumerate(zip(colours, halves)):
        cy, cx = 12 + 24 * o, int(rng.integers(16, 48))
        rgb[i, k, cy - a:cy + a, cx - b:cx + b] = colour
        seg[i, k, cy - a:cy + a, cx - b:cx + b] = o + 1
    for k in range(t - 1):
      nxt = perception.observe(rgb[i, k + 1], seg[i, k + 1], n_max, 2, grid=GRID,
                               as_observed=False)
      actions[i, k] = (k % 2, *np.asarray(nxt.poses[k % 2]).tolist())
  scores = np.tile(np.linspace(0, 1, t, dtype=np.float32), (n, 1))
  return FakeTrajectories(rgb, seg, scores, np.zeros((n, t, n_max, 7), np.float32), actions,
                          np.full(n, 2, np.int16))


def write_dataset(d, traj: FakeTrajectories, split, shard_size: int = 2, environment=None,
                  n_max: int = 3) -> str:
  """A finished dataset folder (``tsjax.data.schema``) holding ``traj``: shards of
  ``shard_size`` trajectories, the given split codes, zeros where the policy reads
  nothing."""
  n, t = traj.scores.shape
  split = np.asarray(split, np.int8)
  env = np.zeros(n, np.int8) if environment is None else np.asarray(environment, np.int8)
  full = {"rgb": traj.rgb, "seg": traj.seg, "scores": traj.scores, "poses": traj.poses,
          "actions": traj.actions, "num_objects": traj.num_objects,
          "depth": np.zeros(traj.seg.shape, np.float16),
          "categories": np.zeros((n, n_max), np.int16),
          "instance_ids": np.zeros((n, n_max), np.int16),
          "actions_metric": np.zeros((n, t - 1, 3), np.float32),
          "template": np.zeros(n, np.int32), "environment": env, "split": split,
          "index": np.arange(n, dtype=np.int64)}
  os.makedirs(d, exist_ok=True)
  names = []
  for k, lo in enumerate(range(0, n, shard_size)):
    names.append(schema.shard_name(k))
    arrays = {name: np.asarray(full[name][lo:lo + shard_size], dtype)
              for name, (dtype, _) in schema.ARRAYS.items()}
    shards.write_npz(os.path.join(d, names[-1]), arrays)
  manifest = {"format": schema.FORMAT, "schema_version": schema.SCHEMA_VERSION,
              "image_size": list(traj.rgb.shape[2:4]), "T": t, "max_objects": n_max,
              "shards": names, "categories": ["bar"], "complete": True}
  with open(os.path.join(d, schema.MANIFEST), "w", encoding="utf-8") as f:
    json.dump(manifest, f)
  return str(d)


def random_batch(b: int = 4, n: int = 3, seed: int = 0) -> SceneBatch:
  """A random SceneBatch in the tiny config's layout (pooled 24×32 images, S = 8 crops,
  16-pixel encoder patches); transition 2 is done."""
  rng = np.random.default_rng(seed)
  h, w = SIZE[0] // CFG.downsample, SIZE[1] // CFG.downsample
  side = 8
  objects = np.tile([True, True, False], (b, 1))

  def scenes():
    observed = rng.integers(0, 256, (b, n, side, side, 4), np.uint8)
    observed[..., 3] = np.where(observed[..., 3] > 128, 255, 0)
    observed[..., :3] = np.where(observed[..., 3:] > 0, observed[..., :3], 0)
    origin = np.stack([rng.integers(0, h - side, (b, n)), rng.integers(0, w - side, (b, n))],
                      -1).astype(np.int32)
    return data_lib.Scenes(rng.integers(0, 256, (b, h, w, 3), np.uint8), observed, origin,
                           objects)

  action = np.stack([rng.integers(0, 2, b), rng.integers(0, GRID[0], b),
                     rng.integers(0, GRID[1], b), rng.integers(0, 2, b)], -1).astype(np.int32)
  done = np.arange(b) == 2
  return SceneBatch(scenes=scenes(), next_scenes=scenes(),
                    patches=rng.integers(0, 256, (b, n, 16, 16, 4), np.uint8),
                    action=action, reward=done.astype(np.float32), done=done)
