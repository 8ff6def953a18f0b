"""The tidying policy's config (implicit Q-learning, ``tsjax.policy``) and its presets."""

from __future__ import annotations

import dataclasses

from tsjax import camera
from tsjax.config.base import DTYPES, SCHEDULES, ConfigError

TRUNK_STAGES = {4: 1, 8: 2, 16: 3, 32: 4}  # policy trunk stride -> ResNet-18 stages kept
RUN_FIELDS = ("workers",)  # IQLConfig fields a resumed run may change (not what is trained)


class PolicyError(ValueError):
  """Bad policy input (``IQLConfig`` and ``tsjax.policy``): a config value, a dataset that
  does not fit, a checkpoint mismatch."""


@dataclasses.dataclass(frozen=True)
class IQLConfig:
  """Implicit Q-learning for the tidying policy (``tsjax.policy``); defaults are the
  published values.

  gamma, tau, beta, target_rate are IQL's (paper §V-A: tau = 0.7, beta = 3); Adam(W) at
  lr 1e-4 with weight decay 1e-5; ResNet-18 trunks of width 64 as in the paper.
  ``dtype`` is the compute dtype of the actor, critic and V in training and in the
  planner's prior (``"bfloat16"``: convolutions, matmuls and activations in bf16;
  parameters, optimiser state, batch-norm statistics, the losses and the logits in float32).
  """

  gamma: float = 0.9  # discount of eq. 6
  tau: float = 0.7  # expectile of eq. 5
  beta: float = 3.0  # inverse temperature of eq. 7
  target_rate: float = 0.005  # Polyak step of the target critic
  lr: float = 1e-4  # AdamW learning rate (peak of the schedule)
  weight_decay: float = 1e-5
  schedule: str = "constant"  # "constant" or "warmup_cosine" (decays to 0 at ``steps``)
  warmup: int = 0  # warmup_cosine: warm-up steps
  batch: int = 16  # transitions per step
  steps: int = 20000
  width: int = 64  # ResNet-18 base width (stage widths width * [1, 2, 4, 8])
  downsample: int = 1  # trunk and V see the images average-pooled by this factor
  trunk_stride: int = 8  # of the trunk's map on its input: 4, 8, 16 or 32 (stages 1..4)
  patch_size: int = 32  # side the bin-0 object patch is resized to for its encoder
  feature_dim: int = 32  # object feature and reduced trunk channels (paper: 32)
  hidden: int = 64  # channels of the hidden 1×1 conv of the head
  locate: bool = False  # a 4th trunk channel: o_i's own footprint where it stands now (not
  #                       in the paper, whose I_{-o_i} hides where the object is)
  grid: tuple[int, int] = camera.DEFAULT_GRID  # (Hg, Wg)
  num_bins: int = 2  # R rotation bins
  seed: int = 0
  checkpoint_every: int = 200  # steps between checkpoints
  eval_batch: int = 16  # states per evaluation call
  dtype: str = "float32"  # compute dtype, one of DTYPES; parameters are float32 either way
  workers: int = 0  # processes observing the training states once per dataset (0: every
  #                   local core); what is trained does not depend on it

  def __post_init__(self):
    def check(ok, msg):
      if not ok:
        raise PolicyError(f"IQLConfig.{msg}")
    check(0.0 <= self.gamma <= 1.0, f"gamma: expected in [0, 1], got {self.gamma!r}")
    check(0.0 <= self.tau <= 1.0, f"tau: expected in [0, 1], got {self.tau!r}")
    check(self.beta >= 0.0, f"beta: expected >= 0, got {self.beta!r}")
    check(0.0 < self.target_rate <= 1.0,
          f"target_rate: expected in (0, 1], got {self.target_rate!r}")
    check(self.lr > 0.0, f"lr: expected > 0, got {self.lr!r}")
    check(self.schedule in SCHEDULES,
          f"schedule: expected 'constant' or 'warmup_cosine', got {self.schedule!r}")
    check(self.schedule == "constant" or 0 <= self.warmup < self.steps,
          f"warmup: expected 0 <= warmup < steps, got {self.warmup!r}")
    check(self.batch > 0 and self.steps >= 0, "batch / steps: expected batch > 0, steps >= 0")
    check(self.width > 0, f"width: expected > 0, got {self.width!r}")
    check(self.trunk_stride in TRUNK_STAGES,
          f"trunk_stride: expected one of {sorted(TRUNK_STAGES)}, got {self.trunk_stride!r}")
    check(self.downsample >= 1, f"downsample: expected >= 1, got {self.downsample!r}")
    check(self.patch_size >= 8, f"patch_size: expected >= 8, got {self.patch_size!r}")
    check(len(self.grid) == 2 and min(self.grid) > 0, f"grid: bad value {self.grid!r}")
    check(self.num_bins >= 1, f"num_bins: expected >= 1, got {self.num_bins!r}")
    check(self.checkpoint_every > 0 and self.eval_batch > 0,
          "checkpoint_every / eval_batch: expected > 0")
    if self.dtype not in DTYPES:
      raise ConfigError(f"IQLConfig.dtype: expected one of {DTYPES}, got {self.dtype!r}")
    check(isinstance(self.workers, int) and self.workers >= 0,
          f"workers: expected an integer >= 0, got {self.workers!r}")


def policy_quick() -> IQLConfig:
  """The quick preset: the policy stage in <= ~12 min on 2 CPU cores (data caching included).

  Width-16 ResNet-18s; the trunk and V see the 96×128 images pooled to 48×64 and the trunk
  stops after stage 1, whose stride-4 map is the 12×16 grid: the receptive field in table
  pixels of the full image's stride-8 map at half the cost per step, and as accurate
  (measured: top5 0.117 vs 0.094 after 200 steps). A larger, warm-up-cosine learning rate than the published 1e-4, which is
  too slow for ~1k steps; batch 8 (as good as 16 per step here, at half the cost).
  1,600 steps: about two passes over the 6,872 transitions of the quick dataset's main part
  (the planner's half of the training split), and as accurate as one pass over the whole
  split (measured: val top5 0.208 / object_top1 0.334 against 0.211 / 0.320). ``locate``:
  with the object's own footprint as a 4th trunk channel, val top5 0.221 and object_top1
  0.301 against 0.195 and 0.276 without, on the whole split (chance 0.019 and 0.242; 2,264
  val transitions).
  """
  return IQLConfig(width=16, downsample=2, trunk_stride=4, batch=8, steps=1600, lr=1e-3,
                   schedule="warmup_cosine", warmup=80, checkpoint_every=100, locate=True)


def policy_paper() -> IQLConfig:
  """The published scale: ResNet-18s of width 64 on the full image, stride-32 trunk (12×15
  at 360×480, resized to the grid), Adam(W) 1e-4."""
  return IQLConfig(width=64, downsample=1, trunk_stride=32, batch=16, steps=50000,
                   checkpoint_every=1000)


def policy_tiny() -> IQLConfig:
  """Tests and CI: width 8, a handful of steps, the data observed in one process (starting
  workers costs more than a tiny dataset's states)."""
  return IQLConfig(width=8, downsample=2, trunk_stride=4, batch=4, steps=4, lr=1e-3,
                   checkpoint_every=2, eval_batch=4, workers=1)


def policy_preset(name: str) -> IQLConfig:
  """The policy config of the train preset ``name``: ``policy_quick``, ``policy_paper`` or
  ``policy_tiny``; the published defaults ``IQLConfig()`` for any other name."""
  makers = {"quick": policy_quick, "paper": policy_paper, "tiny": policy_tiny}
  return makers.get(name, IQLConfig)()
