"""Shared cases of the policy tests: a tiny config, synthetic PatchScenes, trajectories and
cached transitions (imported by the tests in this folder)."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import config as config_lib
from tsjax import perception
from tsjax.policy import iql
from tsjax.policy.data import OfflineData
from tsjax.types import PatchScene

SIZE = (48, 64)
GRID = (6, 8)
CFG = dataclasses.replace(config_lib.policy_tiny(), grid=GRID, patch_size=16)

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


def random_data(f: int = 6, n: int = 3, seed: int = 0) -> OfflineData:
  """Random cached arrays in OfflineData's layout (no dynamics needed)."""
  rng = np.random.default_rng(seed)
  h, w = SIZE[0] // 2, SIZE[1] // 2
  action = np.stack([rng.integers(0, 2, f), rng.integers(0, GRID[0], f),
                     rng.integers(0, GRID[1], f), rng.integers(0, 2, f)], -1).astype(np.int32)
  done = np.arange(f) % 3 == 2
  frame = np.arange(f, dtype=np.int32)
  return OfflineData(
      images=rng.integers(0, 256, (f, n, h, w, 3), np.uint8),
      scene=rng.integers(0, 256, (f, h, w, 3), np.uint8),
      patches=rng.integers(0, 256, (f, n, 16, 16, 4), np.uint8),
      objects=np.tile([True, True, False], (f, 1)),
      valid=rng.uniform(size=(f, n, *GRID, 2)) < 0.7,
      next_frame=np.where(done, frame, frame + 1).astype(np.int32), action=action,
      reward=done.astype(np.float32), done=done)
