"""The tidiness discriminator Ψθ: S -> [0, 1] (paper §V-A) and its validation (§VI-A).

Ψθ is a ResNet-18 whose last layer has one output, squashed by a sigmoid, trained by
regression on ψ_t = (t - 1) / (T - 1) (eq. 3). Its input is the table image with the
background removed: pixels whose segmentation id is <= 0 (table and nothing) are set to 0
before the ImageNet normalisation (the paper removes it with SAM; we have the masks). The
binary ablation (TSMCTS-binary) labels only the tidy frame t = T with 1.

Validation treats "tidy" as a binary decision, Ψθ(s) >= ξ, with the frames ψ = 1 as the
positives: precision and recall as ξ sweeps 0 -> 1 (the paper's Fig. 6 left; ξ = 0.85 is the
success threshold), and Spearman's ρ between the score and the frame index t.

Modules: ``network`` (the input, the network, the loss of Eq. 3, the score functions the
planner calls), ``train`` (the ensemble's vmapped step, ``fit`` and ``fit_ensemble`` with their
checkpoints, ``load``), ``predict`` (``predict`` and ``predict_members`` from arrays or a
streamed ``FrameStore``) and ``metrics`` (precision and recall against ξ, Spearman's ρ, the
plots).
"""

from tsjax.scorer.metrics import (SUMMARY_HEADER, THRESHOLDS, evaluate, mean_by_t,
                                  plot_precision_recall, plot_score_by_t, pr_curve,
                                  precision_recall, rankdata, recall_by_group, spearman,
                                  summary_row)
from tsjax.scorer.network import (Augment, TrainingDiverged, TrainState, augment, frame_index,
                                  init, loss, make_ensemble_score_fn, make_score_fn,
                                  network_config, object_mask, optimizer, pessimistic,
                                  prepare, score, targets, train_step)
from tsjax.scorer.predict import predict, predict_members
from tsjax.scorer.train import Frames, ensemble_step, fit, fit_ensemble, is_finished, load

__all__ = [
    "Augment", "Frames", "SUMMARY_HEADER", "THRESHOLDS", "TrainState", "TrainingDiverged",
    "augment", "ensemble_step", "evaluate", "fit", "fit_ensemble", "frame_index", "init",
    "is_finished", "load", "loss", "make_ensemble_score_fn", "make_score_fn", "mean_by_t",
    "network_config", "object_mask", "optimizer", "pessimistic", "plot_precision_recall",
    "plot_score_by_t", "pr_curve", "precision_recall", "predict", "predict_members", "prepare",
    "rankdata", "recall_by_group", "score", "spearman", "summary_row", "targets", "train_step",
]
