"""The tidiness discriminator Ψθ: S -> [0, 1] (paper §V-A) and its validation (§VI-A).

Ψθ is a ResNet-18 whose last layer has one output, squashed by a sigmoid, trained by
regression on ψ_t = (t - 1) / (T - 1) (eq. 3). Its input is the table image with the
background removed: pixels whose segmentation id is <= 0 (table and nothing) are set to 0
before the ImageNet normalisation (the paper removes it with SAM; we have the masks). The
binary ablation (TSMCTS-binary) labels only the tidy frame t = T with 1.

Validation treats "tidy" as a binary decision, Ψθ(s) >= ξ, with the frames ψ = 1 as the
positives: precision and recall as ξ sweeps 0 -> 1 (the paper's Fig. 6 left; ξ = 0.85 is the
success threshold), and Spearman's ρ between the score and the frame index t.
"""

from __future__ import annotations

import functools
import math
import os
from typing import Callable, Mapping, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import names
from tsjax import config as config_lib
from tsjax.config import ScorerConfig
from tsjax.nn import checkpoint, optim, preprocess, resnet

Array = jax.Array

THRESHOLDS = tuple(np.round(np.linspace(0.0, 1.0, 101), 2).tolist())  # ξ sweep of the curve


class TrainingDiverged(RuntimeError):
  """The loss became NaN or infinite; the last good checkpoint is kept."""

  def __init__(self, name: str, step: int, epoch: int, kept: int):
    self.step, self.epoch = step, epoch
    kept_msg = f"kept the checkpoint after epoch {kept}" if kept else "no checkpoint kept"
    super().__init__(f"{name}: loss is not finite at step {step} (epoch {epoch + 1}); "
                     f"training stopped, {kept_msg}")


class TrainState(NamedTuple):
  params: dict  # ResNet-18 weights
  state: dict  # BatchNorm running statistics
  opt: optim.AdamState  # Adam moments and step count


class Augment(NamedTuple):
  """Layout-preserving augmentation (static: ``translate_px`` sets padding shapes)."""

  translate_px: int  # shift by U{-t..t} pixels along each axis (zeros come in)
  brightness: float  # whole image times U(1 - b, 1 + b)
  color: float  # each channel times U(1 - c, 1 + c)


# ------------------------------------------------------------------------------ the input


def object_mask(seg: Array) -> Array:
  """[..., H, W_] segmentation ids -> bool mask of object pixels (id >= 1; the table is 0,
  nothing is -1)."""
  return seg > 0


def _normalise(rgb01: Array, mask: Array) -> Array:
  return preprocess.normalise(jnp.where(mask[..., None], rgb01, 0.0))


def prepare(rgb: Array, object_mask: Array) -> Array:
  """The scorer's input: background removed, then ImageNet-normalised.

  Args:
    rgb: [..., H, W_, 3] uint8 (0-255) or float (0-1), e.g. an image read from disk or a
      ``dynamics.composite`` of a planning state.
    object_mask: [..., H, W_] bool, True on object pixels (``object_mask(seg)``, or a mask
      read from disk).

  Returns:
    [..., H, W_, 3] float32; pixels outside the mask are 0 before normalisation.
  """
  rgb = jnp.asarray(rgb)
  if rgb.shape[-1] != 3 or jnp.shape(object_mask) != rgb.shape[:-1]:
    raise ValueError(f"prepare: need rgb [...,H,W,3] and mask [...,H,W], got "
                     f"{rgb.shape} and {jnp.shape(object_mask)}")
  return _normalise(preprocess.to_unit(rgb), jnp.asarray(object_mask, bool))


def augment(key: Array, rgb01: Array, mask: Array, aug: Augment) -> tuple[Array, Array]:
  """Jitter a batch without changing what its layouts mean: per-image brightness and
  colour gains, and one small translation shared by the batch (a dynamic slice; no flips:
  left and right matter on a table). Consumes ``key``.

  Args:
    key: PRNG key.
    rgb01: [B, H, W_, 3] float32 in [0, 1].
    mask: [B, H, W_] bool object masks (moved with the images).
    aug: the augmentation's ranges.

  Returns:
    (rgb01 [B, H, W_, 3], mask [B, H, W_]).
  """
  if rgb01.ndim != 4 or mask.shape != rgb01.shape[:3]:
    raise ValueError(f"augment: need rgb [B,H,W,3] and mask [B,H,W], got {rgb01.shape}, "
                     f"{mask.shape}")
  b, h, w = mask.shape
  k_b, k_c, k_t = jax.random.split(key, 3)
  gain = jax.random.uniform(k_b, (b, 1, 1, 1), minval=1 - aug.brightness,
                            maxval=1 + aug.brightness)
  gain = gain * jax.random.uniform(k_c, (b, 1, 1, 3), minval=1 - aug.color,
                                   maxval=1 + aug.color)
  rgb01 = jnp.clip(rgb01 * gain, 0.0, 1.0)
  t = aug.translate_px
  if t > 0:
    off = jax.random.randint(k_t, (2,), 0, 2 * t + 1)
    pad = ((0, 0), (t, t), (t, t))
    rgb01 = jax.lax.dynamic_slice(jnp.pad(rgb01, pad + ((0, 0),)), (0, off[0], off[1], 0),
                                  (b, h, w, 3))
    mask = jax.lax.dynamic_slice(jnp.pad(mask, pad), (0, off[0], off[1]), (b, h, w))
  return rgb01, mask


# ---------------------------------------------------------------------------- the network


def network_config(config: ScorerConfig) -> resnet.ResNetConfig:
  return resnet.ResNetConfig(in_channels=3, num_outputs=1, width=config.width)


def init(key: Array, config: ScorerConfig) -> tuple[dict, dict]:
  """Fresh (params, state) of Ψθ. Consumes ``key``."""
  return resnet.init(key, network_config(config))


def score(params: dict, state: dict, x: Array) -> Array:
  """Ψθ(s) = sigmoid(ResNet-18(x)) with eval-mode BN: x [B, H, W_, 3] (``prepare``d) -> [B]."""
  out, _ = resnet.apply(params, state, x, train=False)
  return jax.nn.sigmoid(out[:, 0])


def loss(params: dict, state: dict, x: Array, target: Array) -> tuple[Array, dict]:
  """Eq. 3, L(θ) = E[(Ψθ(s_t) - ψ_t)²], with train-mode BN.

  Args:
    params, state: the network.
    x: [B, H, W_, 3] prepared images.
    target: [B] labels (ψ_t, or the binary labels).

  Returns:
    (mean squared error [], new BN state).
  """
  out, new_state = resnet.apply(params, state, x, train=True)
  return jnp.mean(jnp.square(jax.nn.sigmoid(out[:, 0]) - target)), new_state


def targets(psi: np.ndarray, binary: bool) -> np.ndarray:
  """Training labels from ψ_t: ψ itself, or 1 on the tidy frame (ψ = 1) and 0 elsewhere."""
  psi = np.asarray(psi, np.float32)
  return (psi >= 1.0 - 1e-6).astype(np.float32) if binary else psi


def frame_index(psi: np.ndarray, num_frames: int) -> np.ndarray:
  """t in 1..T of each frame from ψ_t = (t - 1) / (T - 1)."""
  return np.rint(np.asarray(psi) * (num_frames - 1)).astype(np.int64) + 1


def _adam(lr: float | Array = 1e-4) -> optim.Optimizer:
  """The published optimizer, Adam (torch defaults); the state does not depend on ``lr``."""
  return optim.adam(lr)


@functools.partial(jax.jit, static_argnames=("aug",))
def train_step(ts: TrainState, rgb: Array, seg: Array, target: Array, key: Array,
               lr: Array, aug: Augment | None) -> tuple[TrainState, Array]:
  """One Adam step on eq. 3 for a batch; jitted (``aug`` static, ``lr`` traced).

  Args:
    ts: params, BN state and Adam state.
    rgb: [B, H, W_, 3] uint8.
    seg: [B, H, W_] int segmentation ids.
    target: [B] float32 labels.
    key: PRNG key for the augmentation (consumed).
    lr: [] learning rate of this step.
    aug: augmentation ranges, or None for none.

  Returns:
    (new TrainState, loss []).
  """
  rgb01, mask = preprocess.to_unit(rgb), object_mask(seg)
  if aug is not None:
    rgb01, mask = augment(key, rgb01, mask, aug)
  x = _normalise(rgb01, mask)
  (value, new_state), grads = jax.value_and_grad(loss, has_aux=True)(ts.params, ts.state, x,
                                                                       target)
  updates, opt = _adam(lr).update(grads, ts.opt, ts.params)
  return TrainState(optim.apply_updates(ts.params, updates), new_state, opt), value


@jax.jit
def _predict_batch(params: dict, state: dict, rgb: Array, seg: Array) -> Array:
  return score(params, state, prepare(rgb, object_mask(seg)))


def predict(params: dict, state: dict, rgb: np.ndarray, seg: np.ndarray, batch: int = 64,
            progress: bool = False, desc: str = "score") -> np.ndarray:
  """Ψθ of every frame: rgb [F, H, W_, 3] uint8, seg [F, H, W_] -> scores [F] (numpy).

  The last batch is padded so that every call has the same shape (one compilation).
  """
  from tqdm.auto import tqdm

  n = len(rgb)
  out = np.empty((n,), np.float32)
  for start in tqdm(range(0, n, batch), desc=desc, disable=not progress, leave=False):
    idx = np.minimum(np.arange(start, start + batch), n - 1)
    s = _predict_batch(params, state, rgb[idx], seg[idx])
    out[start:start + batch] = np.asarray(s)[:min(batch, n - start)]
  return out


def make_score_fn(params: dict, state: dict) -> Callable[[Array, Array], Array]:
  """``score_fn(rgb [B,H,W,3], mask [B,H,W]) -> [B]`` for the search (not jitted here)."""
  return lambda rgb, mask: score(params, state, prepare(rgb, mask))


def pessimistic(scores: Array, pessimism: float) -> Array:
  """[M, B] member scores -> [B]: their mean less ``pessimism`` times their (population)
  standard deviation. With two members and pessimism 1 that is the lower of the two."""
  return jnp.mean(scores, 0) - pessimism * jnp.std(scores, 0)


def make_ensemble_score_fn(members: Sequence[tuple[dict, dict]], pessimism: float = 0.0
                           ) -> Callable[[Array, Array], Array]:
  """The Ψθ of scorers trained alike with different seeds: ``score_fn`` of
  ``make_score_fn``'s signature over ``members`` = [(params, state)], their mean, or with
  ``pessimism`` κ > 0 their mean less κ standard deviations (``pessimistic``).

  A search maximises its scorer, and so seeks out the states one network over-rates; the
  members' errors are partly independent, so their mean is harder to fool (one member is
  ``make_score_fn`` itself), and a state they disagree on is worth less still with κ > 0.
  The input is preprocessed once for all members.
  """
  if not members:
    raise ValueError("make_ensemble_score_fn: no members")
  if pessimism < 0:
    raise ValueError(f"make_ensemble_score_fn: pessimism must be >= 0, got {pessimism}")
  if len(members) == 1:
    return make_score_fn(*members[0])

  def score_fn(rgb, mask):
    x = prepare(rgb, mask)
    return pessimistic(jnp.stack([score(p, s, x) for p, s in members]), pessimism)

  return score_fn


# ------------------------------------------------------------------------------- training


def _lr_schedule(config: ScorerConfig, total_steps: int) -> np.ndarray:
  """The learning rate of every step, [total_steps]."""
  if config.schedule == "constant" or total_steps < 2:
    return np.full((total_steps,), config.lr, np.float32)
  warmup = min(int(round(config.warmup * total_steps)), total_steps - 1)
  schedule = optim.warmup_cosine(config.lr, warmup, total_steps)
  return np.asarray(jax.vmap(schedule)(jnp.arange(total_steps)), np.float32)


def _checkpoint_meta(config: ScorerConfig, frames: int, epochs_done: int,
                     history: Sequence[float]) -> dict:
  return {"scorer": config_lib.to_dict(config), "frames": int(frames),
          "epochs_done": int(epochs_done), "train_loss": [float(v) for v in history]}


def load(path: str) -> tuple[dict, dict, ScorerConfig]:
  """(params, state, config) of a scorer checkpoint written by ``fit``.

  Raises:
    CheckpointError: missing, corrupt, or not a scorer checkpoint.
  """
  tree, meta = checkpoint.load(path)
  if not isinstance(meta, dict) or "scorer" not in meta or "params" not in tree:
    raise checkpoint.CheckpointError(f"checkpoint {path}: not a scorer checkpoint")
  return tree["params"], tree["state"], config_lib.from_dict(meta["scorer"], ScorerConfig)


def is_finished(path: str, config: ScorerConfig) -> bool:
  """Whether ``path`` holds a scorer of ``config`` trained for all its epochs."""
  if not os.path.exists(path):
    return False
  _, meta = checkpoint.load(path)
  return (meta.get("scorer") == config_lib.to_dict(config)
          and meta.get("epochs_done") == config.epochs)


def fit(config: ScorerConfig, rgb: np.ndarray, seg: np.ndarray, psi: np.ndarray,
        ckpt_path: str, name: str = "scorer", progress: bool = True,
        on_epoch: Callable[[int, float], None] | None = None
        ) -> tuple[dict, dict, list[float]]:
  """Train Ψθ on frames, checkpointing to ``ckpt_path`` after every epoch and resuming
  from it (an interrupted run continues to the same final weights).

  Each epoch visits a permutation of the frames fixed by (seed, epoch) in batches of
  ``config.batch`` (the remainder is dropped); step i's augmentation key is
  ``fold_in(key, i)``.

  Args:
    config: the recipe.
    rgb: [F, H, W_, 3] uint8 frames.
    seg: [F, H, W_] segmentation ids.
    psi: [F] ψ_t of each frame (``config.binary`` turns them into binary labels).
    ckpt_path: checkpoint file (created, resumed and overwritten atomically).
    name: what progress bars and errors call this scorer.
    progress: show tqdm bars.
    on_epoch: called with (epochs done, mean loss of the epoch) after each checkpoint.

  Returns:
    (params, state, train loss per epoch).

  Raises:
    TrainingDiverged: a non-finite loss (the checkpoint of the last good epoch stays).
    CheckpointError: ``ckpt_path`` belongs to another config or other data.
    ValueError: fewer frames than one batch, or inconsistent array shapes.
  """
  from tqdm.auto import tqdm

  n = len(psi)
  if len(rgb) != n or len(seg) != n or rgb.shape[1:3] != seg.shape[1:3]:
    raise ValueError(f"{name}: rgb {rgb.shape}, seg {seg.shape} and psi {np.shape(psi)} "
                     "do not match")
  if tuple(rgb.shape[1:3]) != tuple(config.size):
    raise ValueError(f"{name}: frames are {rgb.shape[1:3]}, the config wants {config.size}")
  if n < config.batch:
    raise ValueError(f"{name}: {n} frames are fewer than one batch of {config.batch}")
  labels = targets(psi, config.binary)
  steps_per_epoch = n // config.batch
  lrs = _lr_schedule(config, steps_per_epoch * config.epochs)
  k_init, k_aug = jax.random.split(jax.random.PRNGKey(config.seed))
  aug = (Augment(config.translate_px, config.brightness, config.color)
         if config.augment else None)

  params, state = init(k_init, config)
  ts = TrainState(params, state, _adam().init(params))
  epochs_done, history = 0, []
  if os.path.exists(ckpt_path):
    tree, meta = checkpoint.load(ckpt_path, like=ts._asdict())
    if meta.get("scorer") != config_lib.to_dict(config) or meta.get("frames") != n:
      raise checkpoint.CheckpointError(
          f"checkpoint {ckpt_path}: made by another {name} config or other data; "
          "choose another run folder")
    ts = TrainState(**jax.tree_util.tree_map(jnp.asarray, tree))
    epochs_done, history = int(meta["epochs_done"]), list(meta["train_loss"])

  for epoch in range(epochs_done, config.epochs):
    order = np.random.default_rng((config.seed, epoch)).permutation(n)
    total, bar = 0.0, tqdm(range(steps_per_epoch), desc=f"{name} epoch {epoch + 1}/"
                           f"{config.epochs}", disable=not progress, leave=False)
    for i in bar:
      step = epoch * steps_per_epoch + i
      idx = np.sort(order[i * config.batch:(i + 1) * config.batch])
      ts, value = train_step(ts, rgb[idx], seg[idx], labels[idx],
                             jax.random.fold_in(k_aug, step), lrs[step], aug)
      value = float(value)
      if not math.isfinite(value):
        raise TrainingDiverged(name, step, epoch, epochs_done)
      total += value
      bar.set_postfix(loss=f"{value:.4f}", refresh=False)
    bar.close()
    history.append(total / steps_per_epoch)
    epochs_done = epoch + 1
    checkpoint.save(ckpt_path, ts._asdict(),
                    _checkpoint_meta(config, n, epochs_done, history))
    if on_epoch is not None:
      on_epoch(epochs_done, history[-1])
  if epochs_done == 0:  # zero epochs: keep the initial weights as the checkpoint
    checkpoint.save(ckpt_path, ts._asdict(), _checkpoint_meta(config, n, 0, history))
  return ts.params, ts.state, history


# -------------------------------------------------------------------------------- metrics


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

