"""The closed loop's configuration: ``AgentConfig``, shared by the planners and the loop."""

from __future__ import annotations

import dataclasses

from tsjax import camera, names
from tsjax.config import PlanConfig, SearchConfig


class AgentError(ValueError):
  """Bad agent input (unknown method, missing network); one-line message."""


@dataclasses.dataclass(frozen=True)
class AgentConfig:
  """The closed loop's knobs; integers that set shapes are static.

  ``plan`` is how every move is planned (the tree search, its c and λ, when an episode
  stops, which axis perception turns the objects about); ``--search NAME`` picks it
  (``tsjax.config.search_preset``). ``batch`` rows plan together (one batched search per
  step; ``run_pool`` refills a row when its episode ends); idle rows are padded so every
  call has the same shape (one compilation).
  """

  plan: PlanConfig = PlanConfig()
  max_steps: int = names.MAX_STEPS  # paper §VI-B
  size: tuple[int, int] = camera.DEFAULT_SIZE  # (H, W) rendered images
  num_bins: int = 2  # R
  max_objects: int = 6  # N slots of a PatchScene
  patch: int | None = None  # P (None: perception's default for the size)
  compact: bool = True  # plan on ``planning_state.compact`` scenes: uint8, patches cut to size
  renderer: str = "pybullet"  # what every state is observed through (the planner's input)
  judge_renderer: str | None = None  # what the judge grades states through (None: renderer)
  batch: int = 8  # B episodes in lockstep
  off_tolerance: float = 0.01  # metres an object may reach past the workspace before it fails
  overlap_tolerance: float = 0.005  # metres two bodies may interpenetrate before it fails
  keep_frames: bool = True  # keep the per-step images (Fig. 8); off for big evaluations
  stop_on_no_gain: bool = True  # with stop_xi > ξ: a table already tidy (Ψθ >= ξ) is not
  #                               moved a last time (step max_steps) by a move whose
  #                               predicted Ψθ is no higher
  place_check: bool = True  # the low-level planner picks a grasp whose hand clears the
  #                           other objects at the place (``robot.PlannerConfig``)
  grasp_retry: bool = True  # a grasp that missed an object is not planned for it again
  #                           (``robot.places.plan_pick_place``'s ``avoid``)

  def __post_init__(self):
    s = self.plan.search
    if self.max_steps < 1 or self.batch < 1 or s.num_simulations < 1:
      raise AgentError("max_steps, batch and search.num_simulations must be >= 1")
    if s.leaves_per_step < 1 or s.num_simulations % s.leaves_per_step:
      raise AgentError(f"search.leaves_per_step={s.leaves_per_step} must divide "
                       f"search.num_simulations={s.num_simulations}")
    if s.final_move not in names.FINAL_MOVES:
      raise AgentError(f"search.final_move={s.final_move!r} is not one of {names.FINAL_MOVES}")

  @property
  def search(self) -> SearchConfig:
    """The tree search's static settings (``plan.search``)."""
    return self.plan.search

  @property
  def grid(self) -> tuple[int, int]:
    """(Hg, Wg), the placement grid of the search (``plan.search.grid``)."""
    return self.plan.search.grid

  @property
  def xi(self) -> float:
    """ξ, the tidiness threshold (paper §VI-A): success, and z of the rollouts."""
    return self.plan.search.xi

  @property
  def stop(self) -> float:
    """The score at which an episode stops: ``plan.stop_xi``, or ξ."""
    return self.xi if self.plan.stop_xi is None else self.plan.stop_xi
