"""A picture of a dataset: frames t = 1 .. T of its first trajectories, with their labels
and moves (``experiments.generate --preview``)."""

from __future__ import annotations

import os

from tsjax import camera, names
from tsjax.data.schema import ARRAYS
from tsjax.data.store import load_shard, manifest_and_shards


def preview(data_dir: str, out_png: str, k: int = 4) -> str:
  """A PNG grid of frames t = 1 .. T (columns) of the first k trajectories (rows), each
  titled with its psi_t; the moved object's place cell is marked with a cross."""
  import matplotlib  # pylint: disable=import-outside-toplevel
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel

  m, paths = manifest_and_shards(data_dir, "to preview")
  rows = []
  for p in paths:
    a = load_shard(p, m)
    rows += [{name: a[name][i] for name in ARRAYS} for i in range(len(a["index"]))]
    if len(rows) >= k:
      break
  rows = rows[:k]
  t_len = m["T"]
  size = tuple(m["image_size"])
  fig, axes = plt.subplots(len(rows), t_len, figsize=(2.6 * t_len, 2.2 * len(rows)),
                           squeeze=False)
  for r, tr in enumerate(rows):
    env = names.BASE_ENVIRONMENTS[int(tr["environment"])]
    tid = m["templates"][int(tr["template"])]["id"]
    for t in range(t_len):
      ax = axes[r, t]
      ax.imshow(tr["rgb"][t])
      ax.set_xticks([])
      ax.set_yticks([])
      ax.set_title(f"t={t + 1}  \u03c8={tr['scores'][t]:.2f}", fontsize=8)
      if t > 0:  # the move that made this frame: where the object was placed
        o, gr, gc, b = (int(v) for v in tr["actions"][t - 1])
        pr, pc = camera.cell_center_pixel(gr, gc, size, tuple(m["grid"]))
        ax.plot([pc], [pr], "x", color="red", ms=6, mew=1.5)
        ax.set_xlabel(f"move obj {o} -> ({gr},{gc}) r{b}", fontsize=7)
    axes[r, 0].set_ylabel(f"#{int(tr['index'])} {env}\n{tid}", fontsize=7)
  fig.tight_layout()
  tmp = out_png + ".tmp.png"
  fig.savefig(tmp, dpi=90)
  plt.close(fig)
  os.replace(tmp, out_png)
  return out_png
