"""A tiny dataset shared by the data tests: six trajectories in three shards, made by one
process unless a test asks for more workers, and a digest of a folder's files."""

import hashlib
import os

from tsjax.data import generation

N_TRAJ, SHARD = 6, 2


def digest(d):
  return {f: hashlib.sha256(open(os.path.join(d, f), "rb").read()).hexdigest()
          for f in sorted(os.listdir(d))}


def generate(d, **kw):
  args = dict(trajectories=N_TRAJ, shard_size=SHARD, seed=3, workers=1, progress=False)
  args.update(kw)
  return generation.generate(str(d), **args)
