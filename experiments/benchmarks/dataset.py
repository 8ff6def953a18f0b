"""Dataset throughput: generation, frames per second with one and with two worker processes
(96x128, PyBullet, physics settling included), by generating a small dataset in a temp dir;
and streaming, the frames per second a ``FrameStore`` decodes and prefetches to the device
in shuffled batches (the scorers' training order)."""

from __future__ import annotations

import os
import tempfile
import time

import numpy as np

from tsjax.data import generation, stream


def frames_per_s(trajectories: int, workers: int, shard_size: int,
                 on_data=None) -> float:
  """Frames (trajectories x T) per second of ``generation.generate``, start-up included;
  ``on_data(folder)``, if given, is called on the dataset before it is deleted."""
  with tempfile.TemporaryDirectory(prefix="tsjax-bench-") as d:
    t0 = time.perf_counter()
    m = generation.generate(d, trajectories=trajectories, workers=workers,
                            shard_size=shard_size, size=(96, 128), renderer="pybullet",
                            seed=0, progress=False)
    seconds = time.perf_counter() - t0
    if on_data is not None:
      on_data(d)
  return trajectories * m["T"] / seconds


def stream_frames_per_s(data_dir: str, batch: int = 32, passes: int = 3) -> float:
  """Frames per second a ``FrameStore`` of ``data_dir`` (rgb and seg, its sidecar built
  first, held in memory) reads and puts on the device, in shuffled batches of ``batch``
  with two decoding threads."""
  import jax  # pylint: disable=import-outside-toplevel
  fs = stream.FrameStore(data_dir, os.path.join(data_dir, "frames"))
  rng = np.random.default_rng(0)
  idx = [np.sort(o[i:i + batch]) for o in (rng.permutation(len(fs)) for _ in range(passes))
         for i in range(0, len(fs) - batch + 1, batch)]
  t0 = time.perf_counter()
  out = None
  for out in stream.prefetch(fs.read, idx, workers=2, depth=2):
    pass
  jax.block_until_ready(out)
  return len(idx) * batch / (time.perf_counter() - t0)


def run(quick: bool = False) -> dict:
  """{"dataset.frames_per_s", "dataset.frames_per_s_2workers", "dataset.stream_frames_per_s"}.

  The one-worker run generates in this process (its first shard pays for building the
  object shapes); the two-worker run includes starting the worker processes. The stream
  is measured on the one-worker run's dataset.
  """
  n = 16 if quick else 96
  shard = n // 8 if not quick else 4
  frames_per_s(4, 1, 4)  # warm the imports and the object kit's caches
  streamed = []
  one = frames_per_s(n, 1, shard, on_data=lambda d: streamed.append(stream_frames_per_s(d)))
  two = frames_per_s(n, 2, shard)
  return {"dataset.frames_per_s": round(one, 1), "dataset.frames_per_s_2workers": round(two, 1),
          "dataset.stream_frames_per_s": round(streamed[0], 1)}


if __name__ == "__main__":
  import json
  print(json.dumps(run()))
