"""Typed, frozen experiment configs and the presets of ``python -m experiments.train``.

A preset is a function that returns a new config: ``quick``, ``paper`` and ``tiny`` a
``TrainConfig``, ``policy_quick``, ``policy_paper`` and ``policy_tiny`` the tidying policy's
``IQLConfig``. Run-level knobs (seed, output folder) come from the command line and are
applied with ``with_seed``. Configs go to and from JSON with ``to_dict`` / ``from_dict``;
``from_dict`` refuses unknown keys and wrong types with a one-line ``ConfigError`` that
names the key.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any, Mapping

from tsjax import camera

SCHEDULES = ("constant", "warmup_cosine")
RENDERERS = ("pybullet", "mujoco")
PRESETS = ("quick", "paper", "tiny")
MAX_ENSEMBLE = 4  # scorers the planner's Ψθ may average
TRUNK_STAGES = {4: 1, 8: 2, 16: 3, 32: 4}  # policy trunk stride -> ResNet-18 stages kept


class ConfigError(ValueError):
  """A config value or a config file is not valid; the message names the key."""


def _check(ok: bool, message: str) -> None:
  if not ok:
    raise ConfigError(message)


def _check_size(size, where: str) -> None:
  _check(isinstance(size, tuple) and len(size) == 2
         and all(isinstance(v, int) and v >= 32 for v in size),
         f"{where}: expected (H, W), two integers >= 32, got {size!r}")


@dataclasses.dataclass(frozen=True)
class ScorerConfig:
  """The tidiness discriminator Ψθ and how it is trained (paper §V-A, §VI-A).

  The published recipe is a ResNet-18 (width 64), Adam at lr 1e-4, batch 16, 10 epochs on
  360×480 images. ``binary`` selects the TSMCTS-binary ablation (label 1 only on the tidy
  frame t = T, 0 otherwise) instead of ψ_t = (t - 1) / (T - 1).
  """

  width: int = 64  # ResNet-18 base width; stage widths are width * [1, 2, 4, 8]
  size: tuple[int, int] = (360, 480)  # (H, W) input pixels, must equal the data's size
  lr: float = 1e-4  # Adam learning rate (peak of the schedule)
  schedule: str = "constant"  # "constant" or "warmup_cosine" (decays to 0 at the end)
  warmup: float = 0.05  # warmup_cosine: fraction of all steps spent warming up
  batch: int = 16
  epochs: int = 10
  binary: bool = False  # TSMCTS-binary labels instead of the regression target ψ_t
  seed: int = 0  # initialisation, data order and augmentation
  augment: bool = True  # layout-preserving jitter only: no flips (left/right matter)
  translate_px: int = 2  # random shift of at most this many pixels, each axis
  brightness: float = 0.1  # image multiplied by U(1 - b, 1 + b)
  color: float = 0.05  # each channel multiplied by U(1 - c, 1 + c)
  eval_batch: int = 64

  def __post_init__(self):
    _check(isinstance(self.width, int) and self.width > 0,
           f"scorer.width: expected a positive integer, got {self.width!r}")
    _check_size(self.size, "scorer.size")
    _check(self.lr > 0, f"scorer.lr: expected > 0, got {self.lr!r}")
    _check(self.schedule in SCHEDULES,
           f"scorer.schedule: expected one of {SCHEDULES}, got {self.schedule!r}")
    _check(0.0 <= self.warmup < 1.0, f"scorer.warmup: expected in [0, 1), got {self.warmup!r}")
    _check(self.batch > 0, f"scorer.batch: expected > 0, got {self.batch!r}")
    _check(self.epochs >= 0, f"scorer.epochs: expected >= 0, got {self.epochs!r}")
    _check(self.translate_px >= 0,
           f"scorer.translate_px: expected >= 0, got {self.translate_px!r}")
    _check(0.0 <= self.brightness < 1.0 and 0.0 <= self.color < 1.0,
           "scorer.brightness / scorer.color: expected in [0, 1)")
    _check(self.eval_batch > 0, f"scorer.eval_batch: expected > 0, got {self.eval_batch!r}")


@dataclasses.dataclass(frozen=True)
class DataConfig:
  """How ``tsjax.data.ttu.generate`` makes the dataset when the run has none."""

  trajectories_per_env: int = 11250  # 4 environments -> 45k trajectories (the paper's scale)
  env: str = "all"
  renderer: str = "pybullet"
  size: tuple[int, int] = (360, 480)
  seed: int = 0
  workers: int = 1

  def __post_init__(self):
    _check(self.trajectories_per_env > 0,
           f"data.trajectories_per_env: expected > 0, got {self.trajectories_per_env!r}")
    _check(self.renderer in RENDERERS,
           f"data.renderer: expected one of {RENDERERS}, got {self.renderer!r}")
    _check_size(self.size, "data.size")
    _check(self.workers > 0, f"data.workers: expected > 0, got {self.workers!r}")


class PolicyError(ValueError):
  """Bad policy input (``IQLConfig`` and ``tsjax.policy``): a config value, a dataset that
  does not fit, a checkpoint mismatch."""


@dataclasses.dataclass(frozen=True)
class IQLConfig:
  """Implicit Q-learning for the tidying policy (``tsjax.policy``); defaults are the
  published values.

  gamma, tau, beta, target_rate are IQL's (paper §V-A: tau = 0.7, beta = 3); Adam(W) at
  lr 1e-4 with weight decay 1e-5; ResNet-18 trunks of width 64 as in the paper.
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


def policy_quick() -> IQLConfig:
  """The quick preset: the policy stage in <= ~12 min on 2 CPU cores (data caching included).

  Width-16 ResNet-18s; the trunk and V see the 96×128 images pooled to 48×64 and the trunk
  stops after stage 1, whose stride-4 map is the 12×16 grid: the receptive field in table
  pixels of the full image's stride-8 map at half the cost per step, and as accurate
  (measured: top5 0.117 vs 0.094 after 200 steps; the stride-32 map upsampled: see the
  issue's note). A larger, warm-up-cosine learning rate than the published 1e-4, which is
  too slow for ~1k steps; batch 8 (as good as 16 per step here, at half the cost).
  1,600 steps: about one pass over the quick dataset's transitions. ``locate``: with the
  object's own footprint as a 4th trunk channel, val top5 0.221 and object_top1 0.301
  against 0.195 and 0.276 without (chance 0.019 and 0.242; 2,264 val transitions).
  """
  return IQLConfig(width=16, downsample=2, trunk_stride=4, batch=8, steps=1600, lr=1e-3,
                   schedule="warmup_cosine", warmup=80, checkpoint_every=100, locate=True)


def policy_paper() -> IQLConfig:
  """The published scale: ResNet-18s of width 64 on the full image, stride-32 trunk (12×15
  at 360×480, resized to the grid), Adam(W) 1e-4."""
  return IQLConfig(width=64, downsample=1, trunk_stride=32, batch=16, steps=50000,
                   checkpoint_every=1000)


def policy_tiny() -> IQLConfig:
  """Tests and CI: width 8, a handful of steps."""
  return IQLConfig(width=8, downsample=2, trunk_stride=4, batch=4, steps=4, lr=1e-3,
                   checkpoint_every=2, eval_batch=4)


def policy_preset(name: str) -> IQLConfig:
  """The policy config of the train preset ``name``: ``policy_quick``, ``policy_paper`` or
  ``policy_tiny``; the published defaults ``IQLConfig()`` for any other name."""
  makers = {"quick": policy_quick, "paper": policy_paper, "tiny": policy_tiny}
  return makers.get(name, IQLConfig)()


@dataclasses.dataclass(frozen=True)
class TrainConfig:
  """Everything ``python -m experiments.train`` does, stage by stage.

  Scorers: the main scorer and the binary ablation train on the same trajectories; the
  independent judge trains on a disjoint part of the training split with another seed
  (``scorer.seed + 1``): every ``judge_every``-th training trajectory of each environment
  goes to the judge (``judge_every = 2``: halves, every environment in both).
  ``ensemble`` networks make the planner's Ψθ and ``judge_ensemble`` (None: as many) the
  judge, each the mean of its members: ``scorer`` and members k = 1 .. ensemble - 1 (seed
  ``scorer.seed + 2k``) on the main part, ``judge`` and its members (seed
  ``scorer.seed + 1 + 2k``) on the judge part.
  ``policy`` is the policy's ``IQLConfig`` (None: ``policy_preset(preset)``) and
  ``evaluation`` the closing closed-loop evaluation's scenarios per environment (None: 1;
  0: no evaluation stage).
  """

  preset: str = "paper"
  data: DataConfig = DataConfig()
  scorer: ScorerConfig = ScorerConfig()
  judge_every: int = 2
  ensemble: int = 1
  judge_ensemble: int | None = None
  policy: IQLConfig | None = None
  evaluation: Any = None

  def __post_init__(self):
    _check(self.judge_every >= 2, f"judge_every: expected >= 2, got {self.judge_every!r}")
    for name in ("ensemble", "judge_ensemble"):
      v = getattr(self, name)
      _check((v is None and name == "judge_ensemble")
             or (isinstance(v, int) and 1 <= v <= MAX_ENSEMBLE),
             f"{name}: expected an integer in [1, {MAX_ENSEMBLE}], got {v!r}")
    _check(self.data.size == self.scorer.size,
           f"scorer.size {self.scorer.size} differs from data.size {self.data.size}")

  def members(self, family: str) -> int:
    """Networks of ``family``: "scorer" (the planner's Ψθ) or "judge"."""
    if family == "judge" and self.judge_ensemble is not None:
      return self.judge_ensemble
    return self.ensemble

  def binary(self) -> ScorerConfig:
    """The TSMCTS-binary ablation: the main scorer's recipe with binary labels."""
    return dataclasses.replace(self.scorer, binary=True)

  def judge(self) -> ScorerConfig:
    """The independent judge: the main recipe with another seed (on disjoint data)."""
    return dataclasses.replace(self.scorer, seed=self.scorer.seed + 1)

  def member(self, k: int) -> ScorerConfig:
    """Member k >= 1 of the planner's scorer: the main recipe with seed
    ``scorer.seed + 2k`` (even offsets; the judge's family has the odd ones)."""
    return dataclasses.replace(self.scorer, seed=self.scorer.seed + 2 * k)

  def judge_member(self, k: int) -> ScorerConfig:
    """Member k >= 1 of the judge: the main recipe with seed ``scorer.seed + 1 + 2k``."""
    return dataclasses.replace(self.scorer, seed=self.scorer.seed + 1 + 2 * k)


def with_seed(config: TrainConfig, seed: int) -> TrainConfig:
  """The same config with the training seed replaced (the dataset's seed is kept)."""
  return dataclasses.replace(config, scorer=dataclasses.replace(config.scorer, seed=seed))


def quick() -> TrainConfig:
  """This 2-core CPU: data + scorer + binary scorer + judge in <= 15 minutes (idle).

  Session 2 doubled the scorers' budget for the closed loop: 1,000 trajectories per
  environment and the judge on one half of the training split (the scorers on the other)
  instead of one third, so that the judge is as well trained as the scorer it grades.
  With one epoch on a third, the judge scored the val split's tidy frames at 0.80 on
  average and passed only 39 % of them at ξ = 0.85. Session 3 raised two epochs to five
  (~8 min a network here): the planner's Ψθ (mean of 2) went from val MSE 0.039 /
  recall@0.85 0.756 / ρ 0.819 to 0.034 / 0.873 / 0.848 on the same data.

  ``ensemble=4, judge_ensemble=2``: the planner's Ψθ is the mean of four networks and the
  judge the mean of two (seeds differ): a search finds the states one network over-rates,
  and more are harder to fool. Session 5 measured four planner networks against two on 200
  paired fresh scenarios (seeds 5-14, same judge): judged tidy 85.5 % against 79 %, better
  in every environment; session 6, on 100 more (seeds 15-19, retrained networks), 88 %
  against 89 %. Pooled over the 300 pairs: 86.3 % against 82.3 %, 33 to 21 discordant
  (sign test p = 0.13). The judge stays at two: it grades, and is not searched against.


  Chosen by measurement on the shared 2-core machine (load 6-12): at 96×128 data is cheap
  (~10-15 trajectories/s with 2 workers) next to training (~35-55 images/s at width 16),
  so the budget buys fresh data seen once rather than more epochs. Width 16 for one epoch
  matched or beat width 8 for two at equal wall time (main scorer val MSE 0.046 vs 0.048,
  binary 0.059 vs 0.067 on 9k frames, both at peak lr 2e-3). Warmup-cosine Adam beats the
  paper's constant lr 1e-4 by far at this few steps (peak 1e-3: val MSE 0.055 vs 0.078
  after the same 2 epochs on 3.7k frames).
  """
  size = (96, 128)
  return TrainConfig(
      preset="quick",
      data=DataConfig(trajectories_per_env=1000, size=size, seed=0, workers=2),
      scorer=ScorerConfig(width=16, size=size, lr=2e-3, schedule="warmup_cosine",
                          warmup=0.05, batch=32, epochs=5),
      judge_every=2,
      ensemble=4,
      judge_ensemble=2,
  )


def paper() -> TrainConfig:
  """The published scale: 360×480, ResNet-18 (width 64), Adam 1e-4, batch 16, 10 epochs,
  ~45k trajectories."""
  size = (360, 480)
  return TrainConfig(
      preset="paper",
      data=DataConfig(trajectories_per_env=11250, size=size, seed=0),
      scorer=ScorerConfig(width=64, size=size, lr=1e-4, schedule="constant", batch=16,
                          epochs=10),
      judge_every=2,
  )


def tiny() -> TrainConfig:
  """Tests and CI: a few trajectories, one epoch, width 8; well under a minute."""
  size = (48, 64)
  return TrainConfig(
      preset="tiny",
      data=DataConfig(trajectories_per_env=3, size=size, seed=0),
      scorer=ScorerConfig(width=8, size=size, lr=1e-3, batch=8, epochs=1, eval_batch=16),
      judge_every=2,
      evaluation=0,  # no closed-loop stage: tests run the evaluation themselves
  )


def preset(name: str) -> TrainConfig:
  """The preset config called ``name`` (one of ``PRESETS``)."""
  makers = {"quick": quick, "paper": paper, "tiny": tiny}
  if name not in makers:
    raise ConfigError(f"unknown preset {name!r} (known: {', '.join(PRESETS)})")
  return makers[name]()


# --- JSON ------------------------------------------------------------------------------


def to_dict(config) -> dict:
  """A JSON-able dict of a config dataclass (tuples become lists)."""

  def plain(v):
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
      return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, (tuple, list)):
      return [plain(x) for x in v]
    if isinstance(v, Mapping):
      return {str(k): plain(x) for k, x in v.items()}
    return v

  return plain(config)


def from_dict(d: Mapping, cls: type = TrainConfig):
  """Rebuild a config of type ``cls`` from ``to_dict``'s output.

  Raises:
    ConfigError: on an unknown key or a value of the wrong type (the message names it).
  """
  return _build(cls, d, cls.__name__)


def _build(cls, d, where: str):
  if not isinstance(d, Mapping):
    raise ConfigError(f"{where}: expected an object, got {type(d).__name__}")
  names = [f.name for f in dataclasses.fields(cls)]
  unknown = [k for k in d if k not in names]
  if unknown:
    raise ConfigError(f"{where}: unknown key {unknown[0]!r}")
  hints = typing.get_type_hints(cls)
  kwargs = {name: _coerce(hints[name], d[name], f"{where}.{name}") for name in names
            if name in d}
  return cls(**kwargs)


def _coerce(hint, value, where: str):
  if hint is Any:
    return value
  if isinstance(hint, type) and dataclasses.is_dataclass(hint):
    return _build(hint, value, where)
  origin = typing.get_origin(hint)
  if origin in (typing.Union, types.UnionType):
    if value is None and type(None) in typing.get_args(hint):
      return None
    hint = next(a for a in typing.get_args(hint) if a is not type(None))
    return _coerce(hint, value, where)
  if origin is tuple:
    if not isinstance(value, (list, tuple)):
      raise ConfigError(f"{where}: expected a list, got {type(value).__name__}")
    args = typing.get_args(hint)
    if len(args) == 2 and args[1] is Ellipsis:
      args = (args[0],) * len(value)
    if len(args) != len(value):
      raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
    return tuple(_coerce(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
  if hint is float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
      raise ConfigError(f"{where}: expected a number, got {value!r}")
    return float(value)
  if hint in (int, bool, str):
    if type(value) is not hint:
      raise ConfigError(f"{where}: expected {hint.__name__}, got {value!r}")
    return value
  return value
