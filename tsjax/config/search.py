"""How the planner searches: the tree search's settings and the named presets of
``--search`` (``tuned``, the default of every command, and ``paper``)."""

from __future__ import annotations

import dataclasses
import math

from tsjax import camera, names
from tsjax.config.base import ConfigError

SEARCH_PRESETS = ("tuned", "paper")


class SearchConfigError(ConfigError):
  """A SearchConfig that cannot run (names the offending field)."""


@dataclasses.dataclass(frozen=True)
class SearchConfig:
  """The tree search's static settings: they fix shapes or control flow (``tsjax.mcts``).

  The defaults are the paper's rules (most visited move, mask-level validity, the root as
  the policy samples it) at a small budget; the commands start from a named preset instead
  (``search_preset``).

  Attributes:
    num_simulations: K simulations per tree; the tree has M = K + 1 nodes.
    num_candidates: C candidate actions drawn per node (C < K, or the search cannot
      compare them).
    leaves_per_step: W leaves per tree per step (K must be a multiple of W).
    rollout_steps: T_rollout moves of the rollout policy before z is read (0: z from the
      leaf).
    max_depth: nodes at this depth are not expanded further.
    xi: the tidiness threshold ξ of z (and of ``leaf_value="binary"``).
    final_move: "visits" (the paper: most visited root candidate), "value" (best mean
      value, the published code's choice) or "max" (the candidate whose subtree holds the
      node of highest leaf value: the first move towards the best state found; see
      ``mcts.subtree_max``).
    leaf_value: "mixed" ((1 - λ)Ψ + λz, Eq. 9), "score" (Ψ alone, the published code's
      no-rollout reward) or "binary" (1 iff Ψ >= ξ).
    terminal_on_collision: the published code's rule: overlapping moves stay candidates and
      lead to a terminal node of value 0 (otherwise they are masked out like moves off the
      table).
    deterministic: no sampling: candidates are the top-C logits (lowest index first among
      equals) and rollouts take the first best action. For tests against ``reference``.
    grid: (Hg, Wg) placement grid of the poses and of the policies' logits.
    clearance: pixels a placement keeps free from other objects and from the workspace's
      edge (``validity.footprints``); 0 is the paper's mask-level rule.
    hand_check: a move is valid only if its object has a feasible grasp where it stands
      and the hand of that grasp (the fingers, or the suction cup) at the target overlaps
      no other object (``validity.footprints`` with ``hands``, on scenes that carry the
      grasps' footprints, ``tsjax.hands``; the closed loop computes them only then).
    root_samples: S > C widens the root (0: off, the paper): S candidates are drawn from
      the prior, their successor states scored by Ψθ in one network call, and the C best
      become the root's candidates (best first). A weak prior's C draws often miss every
      useful move; S draws scored by the network that defines the goal rarely do.
    allow_noop: a move may put an object back where it is (same cell and bin); False
      masks such moves everywhere in the tree and in the rollouts.
    max_batch: the most images one network call inside the search sees (0: no limit):
      the trees' leaves, rollouts and root samples are scored, and the policy evaluated
      (N images a state), in chunks of whole trees run one after another, which bounds
      the search's peak memory on an accelerator. Every tree's result is the same.
  """

  num_simulations: int = 64
  num_candidates: int = 16
  leaves_per_step: int = 1
  rollout_steps: int = 2
  max_depth: int = 7
  xi: float = names.XI
  final_move: str = "visits"
  leaf_value: str = "mixed"
  terminal_on_collision: bool = False
  deterministic: bool = False
  grid: tuple[int, int] = camera.DEFAULT_GRID
  clearance: int = 0
  hand_check: bool = False
  root_samples: int = 0
  allow_noop: bool = True
  max_batch: int = 0


@dataclasses.dataclass(frozen=True)
class PlanConfig:
  """What ``--search NAME`` names: how the closed loop plans each move.

  ``search`` holds the static settings; ``c`` and ``lam`` are traced at run time
  (``mcts.SearchParams``), so a sweep over them is one vmapped call; ``stop_xi`` and
  ``depth_axis`` are how the loop uses the search. The defaults are ``SearchConfig``'s with
  the paper's λ; ``search_tuned`` and ``search_paper`` are the named presets.

  Attributes:
    search: the tree search's static settings.
    c: UCT exploration constant (Eq. 8).
    lam: λ, the weight of the rollout outcome z in a leaf's value (Eq. 9); 0 skips the
      rollouts.
    stop_xi: an episode stops once the planner's Ψθ reaches this (None: ξ, the paper);
      success is still Ψθ >= ξ.
    depth_axis: each object's rotation axis is the ellipse of its footprint (its mask
      back-projected with depth), for the patches and the arm alike; else the mask's.
  """

  search: SearchConfig = SearchConfig()
  c: float = 1.0
  lam: float = 0.3
  stop_xi: float | None = None
  depth_axis: bool = False

  def __post_init__(self):
    if not self.c >= 0:
      raise SearchConfigError(f"c: expected >= 0, got {self.c!r}")
    if not 0.0 <= self.lam <= 1.0:
      raise SearchConfigError(f"lam: expected in [0, 1], got {self.lam!r}")
    if self.stop_xi is not None and not self.search.xi <= self.stop_xi <= 1.0:
      raise SearchConfigError(f"stop_xi: expected in [xi={self.search.xi}, 1], "
                              f"got {self.stop_xi!r}")


def search_tuned() -> PlanConfig:
  """The best setting measured on the quick preset (RESULTS.md, "The tuned search"): K 128,
  128 prior draws scored at the root, one free pixel around every placement, the first move
  towards the best state in the tree, no rollouts (λ 0), tidying on to Ψθ 0.95, rotation
  axes from the objects' footprints."""
  return PlanConfig(
      search=SearchConfig(num_simulations=128, num_candidates=8, final_move="max",
                          clearance=1, root_samples=128),
      c=1.0, lam=0.0, stop_xi=0.95, depth_axis=True)


PAPER_C = math.sqrt(20.0)  # the published code's √c·√(2 ln N / n) with c = 20, in Eq. 8's form
PAPER_SIMULATIONS = 5000  # the published code: 5,000-10,000 iterations a move


def search_paper() -> PlanConfig:
  """The paper's text (§V-C): λ = 0.3, the most visited root move, the mask-level
  validity, the root as the policy samples it, stop at ξ. Where the paper is silent, the
  published code: c = √20 (its exploration term √c·√(2 ln N / n) with c = 20, written in
  Eq. 8's form) and 5,000 simulations a move (it runs 5,000-10,000), depth ≤ 7. C = 8
  candidates per node is tsjax's (the published code widens instead)."""
  return PlanConfig(
      search=SearchConfig(num_simulations=PAPER_SIMULATIONS, num_candidates=8,
                          final_move="visits", clearance=0, root_samples=0),
      c=PAPER_C, lam=0.3, stop_xi=None, depth_axis=False)


def with_simulations(plan: PlanConfig, k: int) -> PlanConfig:
  """``plan`` searching K = ``k`` simulations a move, its candidates per node capped at
  k // 2 (C < K, or the search cannot compare them)."""
  search = dataclasses.replace(plan.search, num_simulations=k,
                               num_candidates=min(plan.search.num_candidates, k // 2))
  return dataclasses.replace(plan, search=search)


def search_preset(name: str) -> PlanConfig:
  """The search preset called ``name`` (one of ``SEARCH_PRESETS``)."""
  makers = {"tuned": search_tuned, "paper": search_paper}
  if name not in makers:
    raise ConfigError(f"unknown search preset {name!r} (known: {', '.join(SEARCH_PRESETS)})")
  return makers[name]()
