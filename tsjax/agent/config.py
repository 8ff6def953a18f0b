"""The closed loop's configuration: ``AgentConfig``, shared by the planners and the loop."""

from __future__ import annotations

import dataclasses

from tsjax import camera, names


class AgentError(ValueError):
  """Bad agent input (unknown method, missing network); one-line message."""


@dataclasses.dataclass(frozen=True)
class AgentConfig:
  """The closed loop's knobs; integers that set shapes are static.

  ``batch`` rows plan together (one batched search per step; ``run_pool`` refills a row
  when its episode ends); idle rows are padded so every call has the same shape (one
  compilation).
  """

  max_steps: int = names.MAX_STEPS  # paper §VI-B
  xi: float = names.XI  # tidiness threshold ξ (paper §VI-A): success, and z of the rollouts
  stop_xi: float | None = None  # stop once Ψθ >= this (None: ξ, the paper); a higher bar
  #                               keeps tidying a table that is only just tidy
  size: tuple[int, int] = camera.DEFAULT_SIZE  # (H, W) rendered images
  grid: tuple[int, int] = camera.DEFAULT_GRID  # (Hg, Wg)
  num_bins: int = 2  # R
  max_objects: int = 6  # N slots of a PatchScene
  patch: int | None = None  # P (None: perception's default for the size)
  renderer: str = "pybullet"
  batch: int = 8  # B episodes in lockstep
  simulations: int = 32  # K simulations per search
  leaves_per_step: int = 1  # W leaves per tree per search step (virtual loss); W divides K
  candidates: int = 8  # C candidate actions per node (C < K, or the search cannot compare)
  clearance: int = 0  # pixels a placement keeps free from the others and the workspace's
  #                     edge (validity.footprints); 0: the paper's mask-level validity
  root_samples: int = 0  # > candidates: prior draws scored at each root, the best C kept
  #                        (``tsjax.mcts.SearchConfig.root_samples``); 0: the paper's root
  off_tolerance: float = 0.01  # metres an object may reach past the workspace before it fails
  overlap_tolerance: float = 0.005  # metres two bodies may interpenetrate before it fails
  keep_frames: bool = True  # keep the per-step images (Fig. 8); off for big evaluations
  stop_on_no_gain: bool = True  # with stop_xi > ξ: a table already tidy (Ψθ >= ξ) is not
  #                               moved a last time (step max_steps) by a move whose
  #                               predicted Ψθ is no higher
  place_check: bool = True  # the low-level planner picks a grasp whose hand clears the
  #                           other objects at the place (``lowlevel.PlannerConfig``)
  grasp_retry: bool = True  # a grasp that missed an object is not planned for it again
  #                           (``lowlevel.plan_pick_place``'s ``avoid``)
  allow_noop: bool = True  # the search may play a move that leaves its object where it is
  #                          (``tsjax.mcts.SearchConfig.allow_noop``)
  depth_axis: bool = False  # each object's rotation axis is its footprint's ellipse (mask
  #                           back-projected with depth: no perspective skew of tall
  #                           objects), for the patches and the arm alike; else the mask's
  final_move: str = "visits"  # the move played from a searched tree: "visits" (the paper),
  #                             "value" or "max" (``tsjax.mcts.SearchConfig.final_move``)

  def __post_init__(self):
    if self.max_steps < 1 or self.batch < 1 or self.simulations < 1:
      raise AgentError("max_steps, batch and simulations must be >= 1")
    if self.leaves_per_step < 1 or self.simulations % self.leaves_per_step:
      raise AgentError(f"leaves_per_step={self.leaves_per_step} must divide "
                       f"simulations={self.simulations}")
    if self.stop_xi is not None and not self.xi <= self.stop_xi <= 1.0:
      raise AgentError(f"stop_xi must lie in [xi={self.xi}, 1], got {self.stop_xi}")
    if self.final_move not in names.FINAL_MOVES:
      raise AgentError(f"final_move={self.final_move!r} is not one of {names.FINAL_MOVES}")

  @property
  def stop(self) -> float:
    """The score at which an episode stops: ``stop_xi``, or ξ."""
    return self.xi if self.stop_xi is None else self.stop_xi
