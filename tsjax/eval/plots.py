"""Pictures of the evaluation: an episode's frames (paper Fig. 8) and its files for
``experiments.tidy``, a sweep's heatmaps, and the notebook's views of a search (moves drawn
on the table, a tree's statistics per depth)."""

from __future__ import annotations

import io
import json
import os

import imageio.v2 as imageio
import matplotlib.pyplot as plt
import numpy as np

from tsjax import camera, names
from tsjax.eval.report import sweep_heatmap_paths, write_atomic


def _figure_png(fig) -> bytes:
  buf = io.BytesIO()
  fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
  return buf.getvalue()


def _figure_rgb(fig):
  fig.canvas.draw()
  return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def _title(kind: str, t: int, score: float, judge: float | None = None) -> str:
  s = f"{kind} s{t}  ψ={score:.2f}"
  if judge is not None and judge == judge:
    s += f"  judge={judge:.2f}"
  return s


def episode_figure(episode, xi: float = names.XI):
  """The paper's Fig. 8 for one episode: predicted states ŝ_t (top row, the planner's
  composite of the chosen move) over observed states s_t (bottom row), with scores."""
  frames = episode.frames
  n = len(frames)
  fig, axes = plt.subplots(2, n, figsize=(2.4 * n, 4.4), squeeze=False)
  for t, f in enumerate(frames):
    top, bottom = axes[0, t], axes[1, t]
    prev = frames[t - 1] if t else None
    if prev is not None and prev.predicted is not None:
      top.imshow(prev.predicted)
      top.set_title(_title("pred", t, prev.predicted_score), fontsize=8)
    else:
      top.axis("off")
    if f.observed is not None:
      bottom.imshow(f.observed)
    bottom.set_title(_title("obs", t, f.observed_score, f.judge_score), fontsize=8,
                     color="green" if f.observed_score >= xi else "black")
    for ax in (top, bottom):
      ax.set_xticks([])
      ax.set_yticks([])
  outcome = "success" if episode.success else f"failure ({episode.failure or 'not tidy'})"
  fig.suptitle(f"{episode.name}: {outcome}, {episode.steps} steps", fontsize=10)
  fig.tight_layout()
  return fig


def _step_figure(image, title: str):
  h, w = image.shape[:2]
  fig, ax = plt.subplots(figsize=(4.0, 4.0 * h / w + 0.4))
  ax.imshow(image)
  ax.set_title(title, fontsize=10)
  ax.set_xticks([])
  ax.set_yticks([])
  return fig


def save_episode(episode, out_dir: str, method: str, xi: float = names.XI,
                 fps: float = 1.0) -> list[str]:
  """Writes one episode's pictures and record into ``out_dir`` (each file atomically):
  ``step_TT_observed.png`` / ``step_TT_predicted.png`` (titles with the scores),
  ``episode.png`` (Fig. 8), ``episode.gif`` (observed and predicted frames in turn) and
  ``episode.json`` (the record of the results JSON plus every step). Returns the names."""
  os.makedirs(out_dir, exist_ok=True)
  written, gif = [], []

  def put(name: str, data: bytes | str):
    write_atomic(os.path.join(out_dir, name), data)
    written.append(name)

  for t, f in enumerate(episode.frames):
    if f.observed is not None:
      fig = _step_figure(f.observed, _title("observed", t, f.observed_score, f.judge_score))
      put(f"step_{t:02d}_observed.png", _figure_png(fig))
      gif.append(_figure_rgb(fig))
      plt.close(fig)
    if f.predicted is not None:
      fig = _step_figure(f.predicted, _title("predicted", t + 1, f.predicted_score)
                         + f"  a={f.action}")
      put(f"step_{t + 1:02d}_predicted.png", _figure_png(fig))
      gif.append(_figure_rgb(fig))
      plt.close(fig)
  fig = episode_figure(episode, xi)
  put("episode.png", _figure_png(fig))
  plt.close(fig)
  if gif:
    h = max(g.shape[0] for g in gif)
    w = max(g.shape[1] for g in gif)
    gif = [np.pad(g, ((0, h - g.shape[0]), (0, w - g.shape[1]), (0, 0)), constant_values=255)
           for g in gif]
    buf = io.BytesIO()
    imageio.mimsave(buf, gif, format="GIF", duration=1000.0 / fps, loop=0)
    put("episode.gif", buf.getvalue())
  record = episode.record(method, xi)
  record["failure"] = episode.failure
  record["frames"] = [{"t": t, "observed_score": _num(f.observed_score),
                       "judge_score": _num(f.judge_score),
                       "action": None if f.action is None else list(f.action),
                       "predicted_score": _num(f.predicted_score)}
                      for t, f in enumerate(episode.frames)]
  put("episode.json", json.dumps(record, indent=1) + "\n")
  return written


def _num(v):
  return float(v) if v == v else None


def plot_sweep(res: dict, json_path: str) -> list[str]:
  """Heatmaps of success rate and tidiness over c × λ, one PNG per K, beside the JSON."""
  cs, lams, ks = res["grid"]["c"], res["grid"]["lam"], res["grid"]["K"]
  paths = sweep_heatmap_paths(json_path, ks)
  for k in ks:
    fig, axes = plt.subplots(1, 2, figsize=(4 + 1.2 * len(lams), 1.2 + 0.6 * len(cs) + 1))
    for ax, key, label in zip(axes, ("success_rate", "tidiness"), ("success rate", "tidiness")):
      m = np.full((len(cs), len(lams)), np.nan)
      for r in res["settings"]:
        if r["K"] == k:
          v = r[key]
          m[cs.index(r["c"]), lams.index(r["lam"])] = np.nan if v is None else v
      im = ax.imshow(m, vmin=0.0, vmax=1.0, cmap="viridis", aspect="auto")
      for i in range(len(cs)):
        for j in range(len(lams)):
          if m[i, j] == m[i, j]:
            ax.text(j, i, f"{m[i, j]:.2f}", ha="center", va="center",
                    color="white" if m[i, j] < 0.6 else "black", fontsize=9)
      ax.set_xticks(range(len(lams)), [f"{v:g}" for v in lams])
      ax.set_yticks(range(len(cs)), [f"{v:g}" for v in cs])
      ax.set_xlabel("λ")
      ax.set_ylabel("c")
      ax.set_title(f"{label}, K = {k}")
      fig.colorbar(im, ax=ax, fraction=0.046)
    fig.tight_layout()
    write_atomic(paths[k], _figure_png(fig))
    plt.close(fig)
  return [paths[k] for k in ks]


def draw_actions(ax, rgb, poses, actions, probs=None, size=None, grid=None):
  """Draw moves (o, row, col, bin) on a table image: an arrow from object o's current
  cell to the target cell, labelled with the object, the bin and the probability."""
  size = size or rgb.shape[:2]
  grid = grid or camera.DEFAULT_GRID
  ax.imshow(rgb)
  colors = ["tab:red", "tab:orange", "tab:cyan", "tab:pink", "tab:olive", "tab:purple"]
  for i, a in enumerate(actions):
    o, row, col, rot = (int(v) for v in a)
    r0, c0 = camera.cell_center_pixel(int(poses[o][0]), int(poses[o][1]), size, grid)
    r1, c1 = camera.cell_center_pixel(row, col, size, grid)
    color = colors[i % len(colors)]
    ax.annotate("", xy=(c1 - 0.5, r1 - 0.5), xytext=(c0 - 0.5, r0 - 0.5),
                arrowprops=dict(arrowstyle="->", color=color, lw=1.5))
    label = f"o{o} r{rot}" + ("" if probs is None else f" {probs[i]:.2f}")
    ax.text(c1 - 0.5, r1 - 0.5, label, color=color, fontsize=7,
            bbox=dict(facecolor="white", alpha=0.6, lw=0, pad=1))
  ax.set_xticks([])
  ax.set_yticks([])
  return ax


def plot_tree_summary(summary: dict):
  """Bar charts of a ``agent.tree_summary``: nodes and visits per depth, and the mean
  leaf value and mean Q per depth. Returns the figure."""
  d = np.arange(len(summary["nodes"]))
  fig, (a0, a1, a2) = plt.subplots(1, 3, figsize=(12, 3))
  a0.bar(d - 0.2, summary["nodes"], 0.4, label="nodes")
  a0.bar(d + 0.2, summary["visits"], 0.4, label="visits N(s)")
  a0.set_xlabel("depth")
  a0.legend()
  a1.plot(d, summary["mean_value"], "o-", label="mean leaf value")
  a1.plot(d, summary["mean_q"], "s--", label="mean Q(s,a)/N(s,a)")
  a1.set_xlabel("depth")
  a1.set_ylim(0, 1)
  a1.legend()
  c = np.arange(len(summary["root_visits"]))
  a2.bar(c, summary["root_visits"], color="tab:gray")
  a2.set_xlabel("root candidate")
  a2.set_ylabel("visits")
  ax2 = a2.twinx()
  ax2.plot(c, summary["root_q"], "o", color="tab:red")
  ax2.set_ylabel("mean value", color="tab:red")
  ax2.set_ylim(0, 1)
  fig.tight_layout()
  return fig
