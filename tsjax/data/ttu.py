"""A TTU-style dataset's settings and its trajectories (paper §III).

``GenerateConfig`` holds everything that decides a dataset's bytes (``check_config`` checks
it, ``settings`` is the manifest's record of it). Trajectory i (``make_trajectory``) is a
messy-to-tidy sequence s_1 .. s_T (T = 5) of one template of one environment, labelled
psi_t = (t - 1) / (T - 1) (Eq. 2, ``tidiness_labels``), with the tidying move between
consecutive frames stored on the default grid and in metres; it draws all of its randomness
from ``np.random.default_rng([seed, i])``.

``tsjax.data.shards`` writes trajectories as shards and the manifest;
``tsjax.data.generation`` makes a dataset folder (worker processes, parts, resume, merge).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from tsjax import camera, ellipse, geometry, names
from tsjax.data.schema import ARRAYS, SPLITS, DatasetError, array_shape

T_DEFAULT = 5
MAX_OBJECTS = 9  # the largest template has 9 objects
NUM_BINS = 2  # rotation bins of the stored grid actions (the published code's R)
RENDERERS = ("pybullet", "mujoco")
DEFAULT_TRAJECTORIES = 800  # about a minute on 2 shared CPU cores
DEFAULT_SHARD_SIZE = 32


@dataclasses.dataclass(frozen=True)
class GenerateConfig:
  """Everything that decides a dataset's bytes."""

  env: str = "all"
  trajectories: int = DEFAULT_TRAJECTORIES
  renderer: str = "pybullet"
  seed: int = 0
  size: tuple[int, int] = camera.DEFAULT_SIZE
  shard_size: int = DEFAULT_SHARD_SIZE
  T: int = T_DEFAULT
  max_objects: int = MAX_OBJECTS
  grid: tuple[int, int] = camera.DEFAULT_GRID
  num_bins: int = NUM_BINS

  @property
  def num_shards(self) -> int:
    return math.ceil(self.trajectories / self.shard_size)

  def shard_range(self, k: int) -> range:
    return range(k * self.shard_size, min((k + 1) * self.shard_size, self.trajectories))

  def settings(self) -> dict:
    """The manifest's record of these settings (compared when a run is resumed)."""
    return {"environment": self.env, "trajectories": self.trajectories,
            "renderer": self.renderer, "seed": self.seed, "image_size": list(self.size),
            "shard_size": self.shard_size, "T": self.T, "max_objects": self.max_objects,
            "grid": list(self.grid), "rotation_bins": self.num_bins}

  @classmethod
  def from_settings(cls, settings: dict, where: str) -> GenerateConfig:
    """The config whose ``settings()`` are ``settings``; DatasetError (naming ``where``)
    for a record that is not one."""
    try:
      cfg = check_config(cls(
          env=settings["environment"], trajectories=settings["trajectories"],
          renderer=settings["renderer"], seed=settings["seed"],
          size=tuple(settings["image_size"]), shard_size=settings["shard_size"],
          T=settings["T"], max_objects=settings["max_objects"],
          grid=tuple(settings["grid"]), num_bins=settings["rotation_bins"]))
    except (KeyError, TypeError) as e:
      raise DatasetError(f"{where}: incomplete settings record ({e!r})") from None
    if cfg.settings() != settings:
      raise DatasetError(f"{where}: settings record of another form "
                         f"({settings_diff(settings, cfg.settings())})")
    return cfg


def check_config(cfg: GenerateConfig) -> GenerateConfig:
  """Validate generation settings; raises DatasetError naming the bad one."""
  if cfg.env not in ("all",) + names.BASE_ENVIRONMENTS:
    raise DatasetError(f"unknown environment {cfg.env!r}; expected all, "
                       f"{', '.join(names.BASE_ENVIRONMENTS)}")
  if cfg.renderer not in RENDERERS:
    raise DatasetError(f"unknown renderer {cfg.renderer!r}; expected pybullet or mujoco")
  for name in ("trajectories", "shard_size", "seed"):
    v = getattr(cfg, name)
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
      raise DatasetError(f"{name} must be an integer, got {v!r}")
  if cfg.trajectories < 1:
    raise DatasetError(f"trajectories must be at least 1, got {cfg.trajectories}")
  if cfg.shard_size < 1:
    raise DatasetError(f"shard size must be at least 1, got {cfg.shard_size}")
  if cfg.seed < 0:
    raise DatasetError(f"seed must be non-negative, got {cfg.seed}")
  if cfg.T < 2:
    raise DatasetError(f"T must be at least 2, got {cfg.T}")
  h, w = cfg.size
  if h <= 0 or w <= 0 or 4 * h != 3 * w:
    raise DatasetError(f"image size {h}x{w} must be positive with H:W = 3:4 (e.g. 96x128)")
  return dataclasses.replace(cfg, trajectories=int(cfg.trajectories),
                             shard_size=int(cfg.shard_size), seed=int(cfg.seed),
                             size=(int(h), int(w)))


def settings_diff(have: dict, want: dict) -> str:
  """The settings that differ, "name have != want; ..." (empty when none do)."""
  return "; ".join(f"{k} {have.get(k)!r} != {v!r}" for k, v in want.items()
                   if have.get(k) != v)


# ---------------------------------------------------------------------------------------
# One trajectory.

def _grid_action(seg: np.ndarray, move, cfg: GenerateConfig) -> tuple[int, int, int]:
  """(row, col, bin) on the grid of a move, from the moved object's mask in s_{t+1}: the
  cell of its centroid and the bin of its ellipse's major axis; from the pose if the mask
  is empty (fully hidden)."""
  mask = seg == move.obj + 1
  if mask.any():
    e = ellipse.fit_ellipse(mask)
    x, y = camera.pixel_to_table(e.center[0], e.center[1], cfg.size)
    yaw = e.major_yaw_deg
  else:
    x, y, yaw = move.x, move.y, move.yaw
  row, col = camera.table_to_cell(x, y, cfg.size, cfg.grid)
  return int(row), int(col), ellipse.rotation_bin(yaw, cfg.num_bins)


def _pose7(obj) -> list[float]:
  return [float(obj.x), float(obj.y), float(obj.z)] + list(geometry.object_quat(obj))


def tidiness_labels(t_len: int) -> np.ndarray:
  """The paper's Eq. 2, ψ_t = (t - 1) / (T - 1) for t = 1 .. T: [T] float32, 0 for the
  messiest frame s_1 and 1 for the tidy s_T."""
  if t_len < 2:
    raise DatasetError(f"a trajectory needs T >= 2 frames, got {t_len}")
  return np.arange(t_len, dtype=np.float32) / (t_len - 1)


def make_trajectory(index: int, cfg: GenerateConfig, renderer, world=None
                    ) -> dict[str, np.ndarray]:
  """Trajectory ``index`` of a dataset: arrays of ``ARRAYS`` without the leading n.

  All randomness comes from ``np.random.default_rng([cfg.seed, index])``; ``world`` is the
  ``physics.World`` that settles the tidy scene (default: the process-wide one).
  """
  from tsjax.world import arrange, objects, templates  # pylint: disable=import-outside-toplevel

  rng = np.random.default_rng([cfg.seed, index])
  env = (names.BASE_ENVIRONMENTS[index % len(names.BASE_ENVIRONMENTS)] if cfg.env == "all"
         else cfg.env)
  pool = templates.templates_for(env)
  tpl = pool[int(rng.integers(len(pool)))]
  tidy = arrange.tidy_scene(rng, tpl, tpl.split, world=world)
  tidy = arrange.reorder(tidy, [int(k) for k in rng.permutation(len(tidy.objects))])
  scenes, moves = arrange.untidy(rng, tidy, cfg.T)
  n, big_n, t_len = len(tidy.objects), cfg.max_objects, cfg.T
  if n > big_n:
    raise DatasetError(f"template {tpl.id} has {n} objects, more than max_objects={big_n}")
  out = {name: np.zeros(array_shape(name, t_len, big_n, cfg.size), dtype)
         for name, (dtype, _) in ARRAYS.items()}
  for t, scene in enumerate(scenes):
    obs = renderer.render(scene)
    out["rgb"][t] = obs.rgb
    out["depth"][t] = obs.depth.astype(np.float16)
    out["seg"][t] = obs.seg.astype(np.int8)
    out["poses"][t, :n] = [_pose7(o) for o in scene.objects]
  out["scores"][:] = tidiness_labels(t_len)
  cat_index = {c: k for k, c in enumerate(objects.CATEGORY_NAMES)}
  out["categories"][:] = -1
  out["categories"][:n] = [cat_index[o.instance.category] for o in tidy.objects]
  out["instance_ids"][:] = -1
  out["instance_ids"][:n] = [o.instance.instance_id for o in tidy.objects]
  out["num_objects"][...] = n
  for t, m in enumerate(moves):
    out["actions"][t] = (m.obj,) + _grid_action(out["seg"][t + 1], m, cfg)
    out["actions_metric"][t] = (m.x, m.y, m.yaw)
  out["template"][...] = tpl.index
  out["environment"][...] = names.BASE_ENVIRONMENTS.index(env)
  out["split"][...] = SPLITS.index(tpl.split)
  out["index"][...] = index
  return out
