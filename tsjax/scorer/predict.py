"""Scoring frames with trained scorers: Ψθ of every frame of a ``Frames`` source (arrays in
memory or a ``tsjax.data.stream.FrameStore``) by one network or by every member of an
ensemble, each batch decoded once for all (``stream.prefetch``).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from tsjax.config import StreamConfig
from tsjax.data import stream

from tsjax.scorer.network import _predict_batch
from tsjax.scorer.train import Frames, _as_frames


def predict_members(members: Sequence[tuple[dict, dict]], frames: Frames, batch: int = 64,
                    progress: bool = False, desc: str = "score",
                    stream_config: StreamConfig = StreamConfig(), dtype: str = "float32"
                    ) -> np.ndarray:
  """Ψθ of every frame by every member, each batch decoded once for all: [M, F] (numpy),
  the networks computing in ``dtype`` (``ScorerConfig.dtype``).

  The last batch is padded so that every call has the same shape (one compilation).
  """
  from tqdm.auto import tqdm  # pylint: disable=import-outside-toplevel

  n = len(frames.psi)
  out = np.empty((len(members), n), np.float32)
  starts = range(0, n, batch)
  idx = (np.minimum(np.arange(s, s + batch), n - 1) for s in starts)
  batches = stream.prefetch(frames.read, idx, stream_config.workers, stream_config.prefetch)
  try:
    for start, (rgb, seg) in zip(tqdm(starts, desc=desc, disable=not progress, leave=False),
                                 batches):
      for k, (params, state) in enumerate(members):
        s = _predict_batch(params, state, rgb, seg, dtype)
        out[k, start:start + batch] = np.asarray(s)[:min(batch, n - start)]
  finally:
    batches.close()
  return out


def predict(params: dict, state: dict, rgb, seg: np.ndarray | None = None, batch: int = 64,
            progress: bool = False, desc: str = "score",
            stream_config: StreamConfig = StreamConfig(), dtype: str = "float32"
            ) -> np.ndarray:
  """Ψθ of every frame: rgb [F, H, W_, 3] uint8 and seg [F, H, W_], or a ``Frames``
  source as ``rgb`` -> scores [F] (numpy), computed in ``dtype``."""
  frames = rgb if seg is None else _as_frames(rgb, seg, np.zeros(len(rgb), np.float32),
                                              desc)
  return predict_members([(params, state)], frames, batch, progress, desc, stream_config,
                         dtype)[0]
