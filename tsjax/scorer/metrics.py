"""Validating the tidiness scorer (paper §VI-A): "tidy" as the decision Ψθ(s) >= ξ with the
frames ψ = 1 as positives (precision and recall as ξ sweeps 0 -> 1, the paper's Fig. 6),
Spearman's ρ against the frame index t, the plots and the summary line."""

from __future__ import annotations

import math
import os
from typing import Mapping, Sequence

import numpy as np

from tsjax import names
from tsjax.scorer.network import frame_index, targets

THRESHOLDS = tuple(np.round(np.linspace(0.0, 1.0, 101), 2).tolist())  # ξ sweep of the curve


def precision_recall(scores: np.ndarray, positive: np.ndarray,
                     xi: float = names.XI) -> tuple[float, float]:
  """Precision and recall of the decision "tidy" = ``scores >= xi``.

  Args:
    scores: [F] Ψθ of each frame.
    positive: [F] bool, the truly tidy frames (ψ = 1).
    xi: the tidiness threshold ξ.

  Returns:
    (precision, recall); precision is 1 when nothing is called tidy (no false positive),
    recall is NaN when there is no positive frame.
  """
  scores, positive = np.asarray(scores), np.asarray(positive, bool)
  called = scores >= xi
  hits = np.sum(called & positive)
  precision = hits / called.sum() if called.any() else 1.0
  recall = hits / positive.sum() if positive.any() else math.nan
  return float(precision), float(recall)


def recall_by_group(scores: np.ndarray, positive: np.ndarray, groups: Sequence[str],
                    xi: float = names.XI) -> dict:
  """{group: recall at ``xi``} over the positive frames of each group (None where a group
  has none): e.g. the share of each environment's truly tidy frames a judge passes, the
  ceiling of that environment's judged success."""
  scores, positive, groups = np.asarray(scores), np.asarray(positive, bool), np.asarray(groups)
  if not len(scores) == len(positive) == len(groups):
    raise ValueError(f"recall_by_group: {len(scores)} scores, {len(positive)} labels and "
                     f"{len(groups)} groups")
  out = {}
  for g in dict.fromkeys(groups.tolist()):
    inside = groups == g
    recall = precision_recall(scores[inside], positive[inside], xi)[1]
    out[str(g)] = None if math.isnan(recall) else recall
  return out


def pr_curve(scores: np.ndarray, positive: np.ndarray,
             thresholds: Sequence[float] = THRESHOLDS) -> dict:
  """{"xi", "precision", "recall"} lists over the threshold sweep (paper Fig. 6 left)."""
  pr = [precision_recall(scores, positive, xi) for xi in thresholds]
  return {"xi": [float(x) for x in thresholds], "precision": [p for p, _ in pr],
          "recall": [r for _, r in pr]}


def rankdata(x: np.ndarray) -> np.ndarray:
  """1-based ranks of x [F], ties given the average of the ranks they span."""
  x = np.asarray(x, np.float64).ravel()
  order = np.argsort(x, kind="mergesort")
  xs = x[order]
  starts = np.concatenate([[0], np.flatnonzero(np.diff(xs) != 0) + 1])
  ends = np.concatenate([starts[1:], [len(x)]])
  ranks = np.empty(len(x), np.float64)
  ranks[order] = np.repeat((starts + ends + 1) / 2.0, ends - starts)
  return ranks


def spearman(x: np.ndarray, y: np.ndarray) -> float:
  """Spearman's ρ: Pearson's correlation of the (tie-averaged) ranks; NaN if one is constant."""
  rx, ry = rankdata(x), rankdata(y)
  if len(rx) != len(ry):
    raise ValueError(f"spearman: {len(rx)} and {len(ry)} values")
  rx, ry = rx - rx.mean(), ry - ry.mean()
  denom = math.sqrt(float(np.sum(rx * rx) * np.sum(ry * ry)))
  return float(np.sum(rx * ry) / denom) if denom > 0 else math.nan


def mean_by_t(scores: np.ndarray, t: np.ndarray, num_frames: int) -> list:
  """Mean score of the frames of each t = 1..T (None where there is none)."""
  scores, t = np.asarray(scores), np.asarray(t)
  return [float(scores[t == k].mean()) if np.any(t == k) else None
          for k in range(1, num_frames + 1)]


def evaluate(scores: np.ndarray, psi: np.ndarray, binary: bool = False,
             num_frames: int = 5, xi: float = names.XI, groups: Sequence[str] | None = None
             ) -> dict:
  """Validation metrics of a scorer (the DESIGN.md ``metrics.json`` keys).

  Args:
    scores: [F] Ψθ of the validation frames.
    psi: [F] their ψ_t.
    binary: the scorer was trained on binary labels (``val_mse`` is against those).
    num_frames: T.
    xi: the threshold of the reported precision and recall.
    groups: [F] a group name per frame (its environment); adds "recall@0.85_by_group".

  Returns:
    {"val_mse", "precision@0.85", "recall@0.85", "spearman_t", "mean_score_by_t",
     "std_score_by_t", "frames", "pr_curve"} (and "recall@0.85_by_group").
  """
  scores, psi = np.asarray(scores, np.float64), np.asarray(psi)
  positive = targets(psi, True).astype(bool)
  t = frame_index(psi, num_frames)
  p, r = precision_recall(scores, positive, xi)
  std = [float(scores[t == k].std()) if np.any(t == k) else None
         for k in range(1, num_frames + 1)]
  extra = {} if groups is None else {
      f"recall@{xi:g}_by_group": recall_by_group(scores, positive, groups, xi)}
  return {
      "val_mse": float(np.mean(np.square(scores - targets(psi, binary)))),
      f"precision@{xi:g}": p, f"recall@{xi:g}": r,
      "spearman_t": spearman(scores, t),
      "mean_score_by_t": mean_by_t(scores, t, num_frames),
      "std_score_by_t": std,
      "frames": int(len(scores)),
      "pr_curve": pr_curve(scores, positive),
      **extra,
  }


# ---------------------------------------------------------------------------------- plots


def _save_figure(fig, path: str) -> None:
  tmp = path + ".tmp"
  fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight")
  os.replace(tmp, path)


def plot_precision_recall(results: Mapping[str, Mapping], path: str, xi: float = names.XI) -> None:
  """Precision and recall of "tidy" against ξ (paper Fig. 6 left), one pair of curves per
  scorer (``results[name]["pr_curve"]``), the ξ line dashed; written atomically as PNG."""
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  fig, ax = plt.subplots(figsize=(5.0, 3.6))
  colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
  for i, (name, res) in enumerate(results.items()):
    curve, width = res["pr_curve"], 2.0 if i == 0 else 1.0
    ax.plot(curve["xi"], curve["precision"], "-", color=colors[i % 10], lw=width,
            label=f"{name} precision")
    recall = [np.nan if v is None else v for v in curve["recall"]]
    ax.plot(curve["xi"], recall, "--", color=colors[i % 10], lw=width, label=f"{name} recall")
  ax.axvline(xi, color="tab:orange", ls=":", lw=1.5, label=f"ξ = {xi:g}")
  ax.set(xlabel="tidiness threshold ξ", ylabel="precision / recall of 'tidy'",
         xlim=(0, 1), ylim=(0, 1.02))
  ax.legend(fontsize=7, loc="lower left")
  ax.grid(alpha=0.3)
  _save_figure(fig, path)
  plt.close(fig)


def plot_score_by_t(results: Mapping[str, Mapping], path: str) -> None:
  """Mean (± std) score of each frame index t per scorer, with the target ψ_t dashed."""
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  fig, ax = plt.subplots(figsize=(5.0, 3.6))
  num_frames = max(len(r["mean_score_by_t"]) for r in results.values())
  t = np.arange(1, num_frames + 1)
  ax.plot(t, (t - 1) / max(num_frames - 1, 1), "k:", lw=1, label="ψ_t target")
  for i, (name, res) in enumerate(results.items()):
    mean = np.array([np.nan if v is None else v for v in res["mean_score_by_t"]], float)
    std = np.array([np.nan if v is None else v
                    for v in res.get("std_score_by_t", [0.0] * len(mean))], float)
    ax.errorbar(t + 0.06 * (i - 1), mean, yerr=std, marker="o", capsize=3, label=name)
  ax.set(xlabel="frame t (1 messy … T tidy)", ylabel="Ψθ on the validation split",
         ylim=(-0.05, 1.05), xticks=t)
  ax.legend(fontsize=8)
  ax.grid(alpha=0.3)
  _save_figure(fig, path)
  plt.close(fig)


def summary_row(name: str, res: Mapping, seconds: float | None = None) -> str:
  """One line of the closing table."""
  def f(v, spec):
    return "   n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)
  by_t = " ".join(f(v, ".2f") for v in res.get("mean_score_by_t", []))
  return (f"{name:<14} {f(res.get('val_mse'), '7.4f')} {f(res.get('precision@0.85'), '6.3f')} "
          f"{f(res.get('recall@0.85'), '6.3f')} {f(res.get('spearman_t'), '6.3f')}  [{by_t}]"
          + (f" {seconds:7.1f}s" if seconds is not None else ""))


SUMMARY_HEADER = (f"{'scorer':<14} {'val_mse':>7} {'P@.85':>6} {'R@.85':>6} {'rho_t':>6}  "
                  "mean score by t")
