"""The main job's configs: the dataset, the tidiness scorers and the presets of
``python -m experiments.train`` (``quick``, ``paper``, ``tiny``)."""

from __future__ import annotations

import dataclasses
from typing import Any

from tsjax.config.base import (DTYPES, RENDERERS, SCHEDULES, ConfigError, _check,
                               _check_size)
from tsjax.config.policy import IQLConfig

PRESETS = ("quick", "paper", "tiny")
MAX_ENSEMBLE = 4  # scorers the planner's Ψθ may average


@dataclasses.dataclass(frozen=True)
class ScorerConfig:
  """The tidiness discriminator Ψθ and how it is trained (paper §V-A, §VI-A).

  The published recipe is a ResNet-18 (width 64), Adam at lr 1e-4, batch 16, 10 epochs on
  360×480 images. ``binary`` selects the TSMCTS-binary ablation (label 1 only on the tidy
  frame t = T, 0 otherwise) instead of ψ_t = (t - 1) / (T - 1). ``dtype`` is the compute
  dtype of training and inference (``"bfloat16"``: convolutions and activations in bf16;
  parameters, Adam moments, batch-norm statistics, the loss and the sigmoid in float32).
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
  dtype: str = "float32"  # compute dtype, one of DTYPES; parameters are float32 either way
  log_every: int = 50  # training losses reach the host every this many steps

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
    _check(self.dtype in DTYPES, f"scorer.dtype: expected one of {DTYPES}, got {self.dtype!r}")
    _check(isinstance(self.log_every, int) and self.log_every > 0,
           f"scorer.log_every: expected a positive integer, got {self.log_every!r}")


ENSEMBLE_STEPS = ("vmap", "loop")


@dataclasses.dataclass(frozen=True)
class StreamConfig:
  """How the scorers read their frames (``tsjax.data.stream``): the compressed frames held
  in memory at most, and the background decoding and device prefetch."""

  cache_mb: int = 1024  # sidecar bytes held in memory when it fits, else read on demand
  workers: int = 2  # background threads decoding upcoming batches
  prefetch: int = 2  # batches decoded and on the device ahead of the running step

  def __post_init__(self):
    for name, low in (("cache_mb", 0), ("workers", 1), ("prefetch", 1)):
      v = getattr(self, name)
      _check(isinstance(v, int) and v >= low,
             f"stream.{name}: expected an integer >= {low}, got {v!r}")


@dataclasses.dataclass(frozen=True)
class DataConfig:
  """How ``tsjax.data.generation.generate`` makes the dataset when the run has none.

  ``workers`` are the rendering processes (None: every core this process may run on,
  ``tsjax.cores.local_cores``); the dataset's bytes do not depend on them.
  """

  trajectories_per_env: int = 11250  # 4 environments -> 45k trajectories (the paper's scale)
  env: str = "all"
  renderer: str = "pybullet"
  size: tuple[int, int] = (360, 480)
  seed: int = 0
  workers: int | None = None

  def __post_init__(self):
    _check(self.trajectories_per_env > 0,
           f"data.trajectories_per_env: expected > 0, got {self.trajectories_per_env!r}")
    _check(self.renderer in RENDERERS,
           f"data.renderer: expected one of {RENDERERS}, got {self.renderer!r}")
    _check_size(self.size, "data.size")
    _check(self.workers is None or (isinstance(self.workers, int) and self.workers > 0),
           f"data.workers: expected a positive integer or null, got {self.workers!r}")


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
  Each family's members train together, one pass over the data feeding all (member k's
  batches are those it would get alone): ``ensemble_step = "vmap"`` steps them as one
  jitted ``train_step`` vmapped over their stacked parameters (equal to training alone up
  to float rounding), ``"loop"`` steps each in turn (bitwise equal to training alone).
  The members spread over the devices side by side (``tsjax.parallel.lanes``); on a CPU
  backend the cores are split into ``cpu_devices`` devices for that (0: one per local core,
  at most as many as the larger ensemble; 1: no split), and every other stage runs on the
  first of them (``tsjax.parallel.split_cpu``). A member's weights do not depend on it.
  ``stream`` sets how the frames are read.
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
  ensemble_step: str = "vmap"
  cpu_devices: int = 0
  stream: StreamConfig = StreamConfig()
  policy: IQLConfig | None = None
  evaluation: Any = None

  def __post_init__(self):
    _check(self.judge_every >= 2, f"judge_every: expected >= 2, got {self.judge_every!r}")
    for name in ("ensemble", "judge_ensemble"):
      v = getattr(self, name)
      _check((v is None and name == "judge_ensemble")
             or (isinstance(v, int) and 1 <= v <= MAX_ENSEMBLE),
             f"{name}: expected an integer in [1, {MAX_ENSEMBLE}], got {v!r}")
    _check(isinstance(self.cpu_devices, int) and self.cpu_devices >= 0,
           f"cpu_devices: expected an integer >= 0, got {self.cpu_devices!r}")
    _check(self.ensemble_step in ENSEMBLE_STEPS,
           f"ensemble_step: expected one of {ENSEMBLE_STEPS}, got {self.ensemble_step!r}")
    _check(self.data.size == self.scorer.size,
           f"scorer.size {self.scorer.size} differs from data.size {self.data.size}")

  def members(self, family: str) -> int:
    """Networks of ``family``: "scorer" (the planner's Ψθ) or "judge"."""
    if family == "judge" and self.judge_ensemble is not None:
      return self.judge_ensemble
    return self.ensemble

  def split_cpu_into(self, cores: int) -> int:
    """The CPU devices ``cpu_devices`` asks for on a machine of ``cores`` local cores."""
    if self.cpu_devices:
      return self.cpu_devices
    return max(1, min(cores, max(self.members("scorer"), self.members("judge"))))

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
  """A 2-core CPU: the dataset, seven scorers and the policy in about half an hour.

  96×128 images, 1,000 trajectories per environment, width-16 ResNet-18s trained five
  epochs with a warm-up-cosine Adam (peak 2e-3): at this size data is cheap next to
  training, so the budget buys fresh data seen once rather than more epochs, and the
  schedule reaches a far lower val MSE than the paper's constant 1e-4 in this few steps.
  The judge trains on one half of the training split (the scorers on the other), so that it
  is as well trained as the scorer it grades. ``ensemble=4, judge_ensemble=2``: the
  planner's Ψθ is the mean of four networks and the judge the mean of two (seeds differ):
  a search finds the states one network over-rates, and more are harder to fool
  (RESULTS.md, "Four planner networks against two"). ``ensemble_step="loop"``: on a CPU
  the vmapped step (grouped convolutions) is slower than the members' own steps, which
  also give each member exactly the weights it would get alone.
  """
  size = (96, 128)
  return TrainConfig(
      preset="quick",
      data=DataConfig(trajectories_per_env=1000, size=size, seed=0),
      scorer=ScorerConfig(width=16, size=size, lr=2e-3, schedule="warmup_cosine",
                          warmup=0.05, batch=32, epochs=5),
      judge_every=2,
      ensemble=4,
      judge_ensemble=2,
      ensemble_step="loop",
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
