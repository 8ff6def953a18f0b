"""The disjoint parts of a dataset that the learners train and validate on.

"main" and "judge" split the training split: within each environment, every
``judge_every``-th training trajectory (in index order) goes to the judge, the rest to the
planner's networks (its scorers and its policy), so nothing the planner uses has seen a
judge trajectory. "val" is the val split (unseen objects and templates).
"""

from __future__ import annotations

import numpy as np

PARTS = ("main", "judge", "val")


def part_mask(split: np.ndarray, index: np.ndarray, part: str, judge_every: int,
              environment: np.ndarray) -> np.ndarray:
  """[n] bool: trajectories of "main", "judge" or "val".

  The judge gets every ``judge_every``-th training trajectory of each environment, counted
  in index order. (Not ``index % judge_every`` alone: the dataset deals environments out
  by ``index % 4``, so with ``judge_every = 2`` parity would hand the judge dining and
  bathroom only and the main scorers coffee and office only.)

  Args:
    split: [n] int, 0 train, 1 val.
    index: [n] int, the global trajectory index.
    part: one of ``PARTS``.
    judge_every: the judge's share is 1 / judge_every of each environment's training split.
    environment: [n] int environment of each trajectory.
  """
  split, index, env = np.asarray(split), np.asarray(index), np.asarray(environment)
  train = split == 0
  rank = np.zeros(index.shape, np.int64)
  for e in np.unique(env[train]):
    at = np.flatnonzero(train & (env == e))
    rank[at[np.argsort(index[at], kind="stable")]] = np.arange(at.size)
  judge = train & (rank % judge_every == judge_every - 1)
  if part == "main":
    return (split == 0) & ~judge
  if part == "judge":
    return (split == 0) & judge
  if part == "val":
    return split == 1
  raise ValueError(f"unknown part {part!r}")
