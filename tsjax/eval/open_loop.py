"""Planning without executing: one search on a scene with everything needed to look at it
(``plan_once``, the notebook), and moves planned on a perceived image, each on the state the
previous one predicts (``plan_moves``, ``experiments.plan``). The closed loop, which executes
its moves and re-observes, is ``tsjax.eval.closed_loop``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import agent, dynamics, hands, names, perception
from tsjax import config as config_lib
from tsjax.config import PlanConfig
from tsjax.eval.errors import EvaluationError
from tsjax.eval.networks import Networks
from tsjax.eval.options import check_known, check_plan


class PlanStep(NamedTuple):
  """One planning step on one scene, with everything needed to look at it."""

  observation: Any  # tsjax.render.Observation of the scene
  observed_score: float  # the planner's Ψθ of the observation
  scene: Any  # the PatchScene (one example, no batch axis)
  action: tuple[int, int, int, int]  # the chosen move
  tree: Any  # the batched tsjax.mcts.Tree (B = 1)
  config: Any  # the agent.AgentConfig used
  score_fn: Any  # the planner's scorer
  prior_fn: Any  # the planner's prior (the policy, or uniform)


def plan_once(nets: Networks, scene, method: str = "tsmcts", plan: PlanConfig | None = None,
              seed: int = 0) -> PlanStep:
  """Observe ``scene`` and run one search on it (no execution), planned by ``plan`` (None:
  the ``tuned`` preset)."""
  if method not in names.SEARCH_METHODS:
    raise EvaluationError(f"plan_once: {method!r} does not search")
  plan = plan or config_lib.search_tuned()
  check_plan(plan)
  cfg = nets.agent_config(plan, batch=1, max_objects=len(scene.objects))
  planner = agent.make_planner(method, nets.score_fn(method), nets.policy, cfg)
  obs, ps = agent.observe(scene, cfg)
  psi = agent.make_batch_score(planner.score_fn)(obs.rgb[None], obs.seg[None] > 0)
  action, tree = agent.make_plan_fn(planner, cfg)(agent.stack([ps]), jax.random.PRNGKey(seed))
  return PlanStep(obs, float(psi[0]), ps, tuple(int(v) for v in action[0]), tree, cfg,
                  planner.score_fn, planner.prior_fn)


class PhotoPlan(NamedTuple):
  """Moves planned on one perceived image (``experiments.plan``)."""

  scene: Any  # the PatchScene of the image (one example, no batch axis)
  score: float  # the planner's Ψθ of the image
  actions: list  # per move: (object, row, col, bin); the list stops at a state with none
  poses: list  # per move: [N, 3] int32 poses after it
  predicted: list  # per move: [H, W, 3] uint8 composite of the state after it
  predicted_scores: list  # per move: Ψθ of that composite
  config: Any  # the agent.AgentConfig planned with


_PHOTO_PLANNERS: dict = {}  # (method, AgentConfig) -> (Networks, Compiled), the latest nets


def _photo_planner(nets: Networks, method: str, cfg) -> agent.Compiled:
  """The jitted pieces of ``method`` on ``nets`` at ``cfg``, made once per (nets, method,
  cfg) so that images planned one after another compile the search once."""
  key = (method, cfg)
  held = _PHOTO_PLANNERS.get(key)
  if held is None or held[0] is not nets:
    planner = agent.make_planner(method, nets.score_fn(method), nets.policy, cfg)
    held = _PHOTO_PLANNERS[key] = (nets, agent.compile_planner(planner, cfg, None))
  return held[1]


def plan_moves(nets: Networks, rgb, masks, depth=None, method: str = "tsmcts",
               plan: PlanConfig | None = None, steps: int = 1, seed: int = 0,
               max_objects: int | None = None) -> PhotoPlan:
  """Perceive an image with its object masks and plan ``steps`` moves, each later one on
  the state the previous one predicts (patch-shift dynamics; nothing is executed).

  Move k uses the key ``fold_in(fold_in(PRNGKey(seed), 0), k)``, the key of the k-th plan
  of episode 0 in ``agent.run_pool``: an image rendered from a scene gives the move the
  closed loop (``closed_loop.tidy_scene``, same seed) makes on that scene first.

  Args:
    nets: the run's networks.
    rgb: [H, W, 3] uint8 in the networks' view and size; masks: [N, H, W] bool disjoint;
    depth: [H, W] metres from the training camera, or None (the masks' axes then).
    method: a search method of ``names.SEARCH_METHODS`` or greedy_policy / random.
    plan: how each move is planned (None: the ``tuned`` preset).
    steps: moves to plan (>= 1).
    seed: the search keys.
    max_objects: N slots of the PatchScene (None: one per mask); planning many images with
      one N compiles the search once.

  Raises:
    EvaluationError: bad arguments; perception.ObservationError: a bad image.
  """
  plan = plan or config_lib.search_tuned()
  check_known(method, names.METHODS, "method")
  if steps < 1:
    raise EvaluationError(f"--steps must be >= 1, got {steps}")
  check_plan(plan)
  if method not in nets.methods([method]):
    raise EvaluationError(f"{nets.run_dir}: method {method!r} needs scorer_binary.ckpt")
  masks = np.asarray(masks, bool)
  if tuple(np.shape(rgb)[:2]) != tuple(nets.size):
    raise EvaluationError(f"the image is {np.shape(rgb)[:2]}, the networks' {nets.size}")
  cfg = nets.agent_config(plan, batch=1, max_objects=max_objects or len(masks))
  ps = perception.observe_masks(rgb, masks, cfg.max_objects, cfg.num_bins, cfg.patch,
                                cfg.grid, depth=depth if cfg.plan.depth_axis else None)
  if cfg.search.hand_check:  # the grasps the low-level planner would pick, as the loop does
    if depth is None:
      raise EvaluationError("--hand-check needs the image's depth (its grasps come from it)")
    seg = np.zeros(masks.shape[1:], np.int32)
    for k, m in enumerate(masks):
      seg[m] = k + 1
    ps = hands.with_hands(ps, seg, depth, agent.planner_config(cfg), cfg.plan.depth_axis)
  compiled = _photo_planner(nets, method, cfg)
  score = float(compiled.score(np.asarray(rgb)[None], masks.any(0)[None])[0])
  key = jax.random.fold_in(jax.random.PRNGKey(seed), 0)
  scene, out = ps, PhotoPlan(ps, score, [], [], [], [], cfg)
  for k in range(steps):
    batch = agent.stack([scene])
    actions, _ = compiled.plan_rows(batch, jax.random.fold_in(key, k)[None])
    action = tuple(int(v) for v in np.asarray(actions)[0])
    if action[0] < 0:  # no valid action: a terminal state
      break
    rgb_k, psi_k = compiled.predict(batch, jnp.asarray(actions))
    scene = scene._replace(poses=dynamics.apply(scene, scene.poses, jnp.asarray(action)))
    out.actions.append(action)
    out.poses.append(np.asarray(scene.poses))
    out.predicted.append(agent.to_uint8(np.asarray(rgb_k)[0]))
    out.predicted_scores.append(float(np.asarray(psi_k)[0]))
  return out
