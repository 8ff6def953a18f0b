"""Dataset generation throughput: frames per second with one and with two worker processes
(96x128, PyBullet, physics settling included), by generating a small dataset in a temp dir."""

from __future__ import annotations

import tempfile
import time

from tsjax.data import ttu


def frames_per_s(trajectories: int, workers: int, shard_size: int) -> float:
  """Frames (trajectories x T) per second of ``ttu.generate``, start-up included."""
  with tempfile.TemporaryDirectory(prefix="tsjax-bench-") as d:
    t0 = time.perf_counter()
    m = ttu.generate(d, trajectories=trajectories, workers=workers, shard_size=shard_size,
                     size=(96, 128), renderer="pybullet", seed=0, progress=False)
    seconds = time.perf_counter() - t0
  return trajectories * m["T"] / seconds


def run(quick: bool = False) -> dict:
  """{"dataset.frames_per_s", "dataset.frames_per_s_2workers"}.

  The one-worker run generates in this process (its first shard pays for building the
  object shapes); the two-worker run includes starting the worker processes.
  """
  n = 16 if quick else 96
  shard = n // 8 if not quick else 4
  frames_per_s(4, 1, 4)  # warm the imports and the object kit's caches
  one = frames_per_s(n, 1, shard)
  two = frames_per_s(n, 2, shard)
  return {"dataset.frames_per_s": round(one, 1), "dataset.frames_per_s_2workers": round(two, 1)}


if __name__ == "__main__":
  import json
  print(json.dumps(run()))
