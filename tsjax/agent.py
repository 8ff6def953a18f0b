"""The closed loop: observe -> plan -> execute -> re-observe (paper §V, §VI-B, Fig. 8).

B episodes advance together on B rows: ``run_pool`` gives a row to the next waiting
episode as soon as its own ends (the evaluation's way), ``run_episodes`` runs lockstep
chunks (the sweeps', whose rows carry per-group search parameters). At each step every
unfinished episode is rendered, perceived (``tsjax.perception.observe``) and scored; one
batched planning call chooses an action for all of them (idle rows are ignored), and
each action is turned into a pick-and-place by the low-level planner
(``tsjax.lowlevel.plan_action``: the cell centre and the bin's major-axis yaw through
``tsjax.camera``) and executed (teleport or a simulated Panda). An episode ends
when the planner's scorer gives Ψθ ≥ ξ (success if nothing failed; ``AgentConfig.stop_xi``
can ask for more before it stops), when a failure rule fires (an object off the
workspace, objects overlapping), or after ``max_steps`` moves. With ``stop_xi`` above ξ,
a table already tidy (Ψθ ≥ ξ) is not moved a last time by a move predicted to score no
higher than the table does (``no_gain``).

Planner kinds (the evaluation's methods):
  ``tsmcts``          TSMCTS: scorer + IQL policy as prior and rollout (paper §V-C).
  ``tsmcts_binary``   the same with the binary-label scorer (the ablation of §VI-B).
  ``uniform_prior``   TSMCTS with the scorer but a uniform prior over valid actions.
  ``greedy_policy``   argmax of the IQL policy, no search.
  ``random``          a uniformly random valid action.

Per step an episode keeps the observed frame with its scores and the predicted frame of
the chosen action (``dynamics.composite`` of the planned poses) with the planner's score,
as in the paper's Fig. 8.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import names
from tsjax import dynamics, geometry, lowlevel, mcts, perception, render
from tsjax import camera
from tsjax.types import Action, Array, PatchScene
from tsjax.world import physics
from tsjax.world.objects import part_points
from tsjax.world.scene import Scene

MASKED = -1e30  # logit of an invalid action
# Episode endings that leave the final state gradable by the judge (no state rule broken).
STATE_OK = ("", "step_limit", "no_valid_action")

ScoreFn = Callable[[Array, Array], Array]  # (rgb [B,H,W,3], mask [B,H,W]) -> [B]
PriorFn = Callable[[PatchScene, Array], Array]  # (scenes [B..], poses [B,N,3]) -> [B,N,Hg,Wg,R]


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
  #                     edge (dynamics.footprints); 0: the paper's mask-level validity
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


class Planner(NamedTuple):
  """What one method queries: its own scorer, an optional policy, and how it plans."""

  method: str  # one of names.METHODS
  score_fn: ScoreFn  # the planner's own scorer Ψθ (decides when the table is tidy)
  prior_fn: PriorFn  # the tree and rollout policy: IQL logits, or uniform over valid actions
  params: Any = None  # search parameters (``tsjax.mcts`` SearchParams), per tree or shared
  notes: str = ""  # e.g. "no policy checkpoint: uniform prior"


class Frame(NamedTuple):
  """One step of an episode (paper Fig. 8): the observed state s_t and the prediction of
  s_{t+1} for the action chosen there."""

  observed: np.ndarray | None  # [H, W, 3] uint8 rendered s_t
  observed_score: float  # Ψθ(s_t), the planner's scorer
  judge_score: float  # Ψ_judge(s_t) (NaN without a judge)
  action: tuple[int, int, int, int] | None  # (object, row, col, bin) chosen at s_t
  predicted: np.ndarray | None  # [H, W, 3] uint8 composite of the planned s_{t+1}
  predicted_score: float  # Ψθ(composite), NaN when no action was taken


@dataclasses.dataclass
class Episode:
  """The record of one closed-loop episode (mutable while it runs)."""

  name: str
  env: str
  scene: Scene  # the current (finally: last) scene
  frames: list[Frame] = dataclasses.field(default_factory=list)
  steps: int = 0  # moves executed
  done: bool = False
  tidy: bool = False  # the planner's scorer reached ξ
  failure: str = ""  # "" | "off_workspace" | "overlap" | "step_limit" | "no_valid_action"
  collisions: int = 0  # overlap events + execution collisions
  out_of_workspace: int = 0  # objects off the workspace at the end
  reports: list = dataclasses.field(default_factory=list)  # lowlevel.ExecutionReport
  final_score: float = float("nan")  # Ψθ of the last observation (the planner's scorer)
  judge_score: float = float("nan")  # Ψ_judge of the last observation
  pending: bool = True  # the current state has not been observed yet
  missed: dict = dataclasses.field(default_factory=dict)  # object -> [Grasp] that missed it

  @property
  def success(self) -> bool:
    return self.tidy and not self.failure

  def judge_success(self, xi: float) -> bool:
    """The judge's grade of the final state: no failure of the state rules (off the
    workspace, overlap) and Ψ_judge ≥ ξ."""
    return self.failure in STATE_OK and self.judge_score >= xi

  def record(self, method: str, xi: float) -> dict:
    """The episode record of the results JSON (DESIGN.md), with two keys more: the
    ``failure`` that ended it ("" when none) and its ``trace``, one entry per observed
    state: the planner's and the judge's scores, the move chosen there, the planner's
    score of its predicted outcome and, for a state left by a move, how the executor
    carried that move out (``execution``: its ``ExecutionReport``'s reason, grasp
    strategy, whether it teleported and the place error in metres; None if the move could
    not be planned)."""
    return {
        "method": method, "env": self.env, "scene": self.name,
        "success": bool(self.success), "judge_success": bool(self.judge_success(xi)),
        "final_score": _finite(self.final_score), "judge_score": _finite(self.judge_score),
        "steps": int(self.steps), "collisions": int(self.collisions),
        "out_of_workspace": int(self.out_of_workspace),
        "final_objects": [{"category": o.instance.category, "x": round(float(o.x), 4),
                           "y": round(float(o.y), 4),
                           "yaw": round(float(geometry.object_yaw(o)), 2)}
                          for o in self.scene.objects],
        "failure": self.failure,
        "trace": [{"score": _round(f.observed_score), "judge": _round(f.judge_score),
                   "action": None if f.action is None else list(f.action),
                   "predicted": _round(f.predicted_score),
                   **({"execution": _execution(self.reports[i - 1])}
                      if 0 < i <= len(self.reports) else {})}
                  for i, f in enumerate(self.frames)],
    }


def _execution(report) -> dict | None:
  if report is None:
    return None
  return {"reason": report.reason, "grasp": report.grasp_strategy,
          "teleported": bool(report.teleported),
          "position_error": _round(report.position_error)}


def _round(v: float) -> float | None:
  v = _finite(v)
  return None if v is None else round(v, 4)


def _finite(v: float) -> float | None:
  return float(v) if np.isfinite(v) else None


# --------------------------------------------------------------------------- failures


class Failures(NamedTuple):
  """What breaks the paper's failure rules in a state (§VI-B)."""

  off: list[int]  # objects off the workspace
  overlapping: list[tuple[int, int]]  # pairs of interpenetrating bodies
  stacked: list[int]  # objects resting on another object instead of the table

  @property
  def overlap(self) -> bool:
    return bool(self.overlapping or self.stacked)


STACKED_Z = 0.01  # metres: a body origin this far above the table rests on something


def body_points(obj) -> np.ndarray:
  """[K, 3] points whose convex hull bounds a placed object, in the table frame (the
  parts' hull points of ``tsjax.world.objects`` at the object's full pose)."""
  quat = obj.quat if obj.quat is not None else geometry.quat_from_yaw(obj.yaw)
  pts = np.concatenate([part_points(p) for p in obj.instance.parts])
  return pts @ geometry.quat_to_matrix(quat).T + np.array([obj.x, obj.y, obj.z])


def off_workspace(scene: Scene, tolerance: float = 0.0) -> list[int]:
  """Objects with a point more than ``tolerance`` outside the workspace (the scene's
  table_x × table_y), measured on the object's true shape, not its footprint box (a
  plate's box at 45° reaches 41 % further than the plate)."""
  (x0, x1), (y0, y1) = scene.table_x, scene.table_y
  out = []
  for i, obj in enumerate(scene.objects):
    p = body_points(obj)
    if (p[:, 0].min() < x0 - tolerance or p[:, 0].max() > x1 + tolerance
        or p[:, 1].min() < y0 - tolerance or p[:, 1].max() > y1 + tolerance):
      out.append(i)
  return out


def failures(scene: Scene, off_tolerance: float = 0.0, overlap_tolerance: float = 0.0
             ) -> Failures:
  """The state failure rules of the paper (§VI-B): objects off the workspace, objects that
  collide and overlap.

  An object is off when its shape leaves the workspace by more than ``off_tolerance``
  (``off_workspace``). Two objects overlap when their bodies interpenetrate by more than
  ``overlap_tolerance`` (``physics.overlapping_pairs`` with a negative margin), or when
  one was put on top of another (its origin ``STACKED_Z`` above the table). The
  tolerances absorb what the planner cannot see: it places masks on a pixel grid.
  """
  return Failures(off_workspace(scene, off_tolerance),
                  list(physics.overlapping_pairs(scene, margin=-overlap_tolerance)),
                  [i for i, o in enumerate(scene.objects) if o.z > STACKED_Z])


# --------------------------------------------------------------------------- perception


def observe(scene: Scene, config: AgentConfig):
  """Render ``scene`` and perceive it: (Observation, PatchScene)."""
  obs = render.render(scene, config.size, config.renderer)
  ps = perception.observe(obs.rgb, obs.seg, config.max_objects, config.num_bins,
                          config.patch, config.grid,
                          depth=obs.depth if config.depth_axis else None)
  return obs, ps


def stack(scenes: Sequence[PatchScene]) -> PatchScene:
  """B PatchScenes -> one batched PatchScene (leading axis B on every field)."""
  return jax.tree.map(lambda *xs: jnp.stack(xs), *scenes)


def to_uint8(rgb) -> np.ndarray:
  return np.asarray(np.clip(np.round(np.asarray(rgb, np.float32) * 255.0), 0, 255), np.uint8)


def action_to_plan(obs, action, config: AgentConfig, avoid=()) -> lowlevel.PlacePlan:
  """(object, row, col, bin) -> the low-level pick-and-place plan (paper §V-B), avoiding
  the grasps ``avoid`` (``lowlevel.same_grasp``)."""
  a = Action(*(int(v) for v in action))
  return lowlevel.plan_action(obs.seg, obs.depth, a, config.num_bins, config.grid,
                              lowlevel.PlannerConfig(place_check=config.place_check,
                                                     depth_axis=config.depth_axis), avoid)


# ------------------------------------------------------------------------------ planning


def uniform_prior_fn(grid: tuple[int, int] = camera.DEFAULT_GRID, clearance: int = 0
                     ) -> PriorFn:
  """Logits 0 on every valid action, MASKED elsewhere (the ``uniform_prior`` method)."""

  def one(scene: PatchScene, poses: Array) -> Array:
    valid = dynamics.valid_actions(scene, poses, None, grid, clearance)
    return jnp.where(valid, 0.0, MASKED)

  return jax.vmap(one)


def _flat_choice(logits: Array, pick: Callable[[Array], Array]) -> Array:
  """[N, Hg, Wg, R] logits -> [4] int32 action chosen by ``pick`` on the flat map, or
  (-1, -1, -1, -1) when no action is valid."""
  flat = logits.reshape(-1)
  k = pick(flat)
  action = jnp.stack(jnp.unravel_index(k, logits.shape)).astype(jnp.int32)
  return jnp.where(flat[k] > MASKED / 2, action, -1)


def greedy_actions(prior_fn: PriorFn, scenes: PatchScene, poses: Array,
                   grid: tuple[int, int] = camera.DEFAULT_GRID, clearance: int = 0) -> Array:
  """[B, 4]: the argmax of the policy's logits over the valid actions (the
  ``greedy_policy`` method)."""
  valid = jax.vmap(lambda s, p: dynamics.valid_actions(s, p, None, grid, clearance))(
      scenes, poses)
  logits = jnp.where(valid, prior_fn(scenes, poses), MASKED)
  return jax.vmap(lambda l: _flat_choice(l, jnp.argmax))(logits)


def random_actions(key: Array, scenes: PatchScene, poses: Array,
                   grid: tuple[int, int] = camera.DEFAULT_GRID, clearance: int = 0) -> Array:
  """[B, 4]: a uniformly random valid action per row (the ``random`` method); row b
  draws with ``jax.random.split(key, B)[b]``."""
  return random_rows(jax.random.split(key, poses.shape[0]), scenes, poses, grid, clearance)


def random_rows(keys: Array, scenes: PatchScene, poses: Array,
                grid: tuple[int, int] = camera.DEFAULT_GRID, clearance: int = 0) -> Array:
  """``random_actions`` with one key per row, ``keys`` [B]."""
  logits = uniform_prior_fn(grid, clearance)(scenes, poses)
  return jax.vmap(lambda k, l: _flat_choice(l, lambda f: jax.random.categorical(k, f)))(
      keys, logits)


def make_planner(method: str, score_fn: ScoreFn, policy_fn: PriorFn | None,
                 config: AgentConfig, params=None, notes: str = "") -> Planner:
  """The planner of one method.

  Args:
    method: one of ``names.METHODS``.
    score_fn: the method's own scorer (the binary one for ``tsmcts_binary``).
    policy_fn: the IQL policy's ``prior_fn`` (``tsjax.iql.make_prior_fn``), or None when
      there is no policy: the IQL methods then fall back to the uniform prior (and say so
      in ``notes``).
    config: the agent config (grid, K).
    params: ``tsjax.mcts.SearchParams`` (c, λ); scalars, or [S] arrays for a sweep.
    notes: carried into the results.

  Raises:
    AgentError: unknown method.
  """
  if method not in names.METHODS:
    raise AgentError(f"unknown method {method!r} (known: {', '.join(names.METHODS)})")
  prior = policy_fn
  if method in names.POLICY_METHODS and policy_fn is None:
    notes = (notes + "; " if notes else "") + f"{method}: no policy, uniform prior"
  if method == "uniform_prior" or prior is None:
    prior = functools.partial(mcts.uniform_prior, grid=config.grid)
  return Planner(method, score_fn, prior, mcts.SearchParams() if params is None else params,
                 notes)


def search_config(config: AgentConfig, **overrides):
  """The ``tsjax.mcts.SearchConfig`` of the agent (K, W, grid, ξ), with overrides."""
  return mcts.SearchConfig(**{"num_simulations": config.simulations, "grid": config.grid,
                              "leaves_per_step": config.leaves_per_step,
                              "num_candidates": config.candidates, "xi": config.xi,
                              "clearance": config.clearance,
                              "root_samples": config.root_samples,
                              "allow_noop": config.allow_noop,
                              "final_move": config.final_move, **overrides})


def make_plan_fn(planner: Planner, config: AgentConfig, settings: int | None = None,
                 search_overrides: dict | None = None, keyed_rows: bool = False):
  """A jitted ``plan(scenes [B..], key) -> (actions [B, 4] int32, tree or None)``.

  Search methods run ONE batched ``tsjax.mcts.search`` for all B trees. With ``settings``
  = S, the B rows are S groups of B / S trees, group s searched with the s-th entry of the
  planner's [S]-shaped ``SearchParams`` (one vmapped call: a c × λ sweep). With
  ``keyed_rows``, ``plan(scenes, keys [B])`` takes one PRNG key per row instead, and row
  b's move depends on its scene and ``keys[b]`` alone (``run_pool``; not with settings).
  A planner whose λ is 0 (one setting) searches without rollouts.
  """
  grid, gap = config.grid, config.clearance
  if keyed_rows and settings is not None:
    raise AgentError("make_plan_fn: keyed_rows does not combine with settings")
  if planner.method == "random":
    draw = random_rows if keyed_rows else random_actions
    return jax.jit(lambda scenes, key: (draw(key, scenes, scenes.poses, grid, gap), None))
  if planner.method == "greedy_policy":
    return jax.jit(lambda scenes, key: (
        greedy_actions(planner.prior_fn, scenes, scenes.poses, grid, gap), None))
  overrides = dict(search_overrides or {})
  if settings is None and np.ndim(planner.params.lam) == 0 and float(planner.params.lam) == 0:
    # λ = 0 gives the rollout's outcome no weight: skip it (half the images per step).
    overrides.setdefault("rollout_steps", 0)
  sc = search_config(config, **overrides)
  run = functools.partial(mcts.search_trees if keyed_rows else mcts.search, config=sc,
                          score_fn=planner.score_fn, prior_fn=planner.prior_fn,
                          rollout_fn=planner.prior_fn)
  if settings is None:
    def plan(scenes, key):
      out = run(scenes, key, planner.params)
      return out.action, out.tree
    return jax.jit(plan)

  def plan_grouped(scenes, key):
    b = scenes.poses.shape[0]
    if b % settings:
      raise AgentError(f"batch {b} is not a multiple of {settings} settings")
    group = lambda x: x.reshape((settings, b // settings) + x.shape[1:])
    keys = jax.random.split(key, settings)
    out = jax.vmap(run)(jax.tree.map(group, scenes), keys, planner.params)
    ungroup = lambda x: x.reshape((b,) + x.shape[2:])
    return ungroup(out.action), jax.tree.map(ungroup, out.tree)
  return jax.jit(plan_grouped)


def make_batch_score(score_fn: ScoreFn):
  """Jitted Ψ of images: (rgb [B,H,W,3] uint8 or float, mask [B,H,W]) -> [B]."""
  return jax.jit(lambda rgb, mask: score_fn(rgb, mask).astype(jnp.float32))


def make_predict(score_fn: ScoreFn, grid: tuple[int, int]):
  """Jitted prediction of the chosen moves: (scenes [B..], actions [B, 4]) ->
  (rgb [B,H,W,3] float32, Ψθ [B]) of ``dynamics.composite`` after the move."""

  def one(scene, action):
    poses = dynamics.apply(scene, scene.poses, jnp.maximum(action, 0))
    return dynamics.composite(scene, poses, None, grid)

  def predict(scenes, actions):
    rgb, mask = jax.vmap(one)(scenes, actions)
    return rgb, score_fn(rgb, mask).astype(jnp.float32)

  return jax.jit(predict)


# ----------------------------------------------------------------------------- the loop


class Compiled(NamedTuple):
  """The jitted pieces one planner needs in the loop (build once, reuse for every chunk)."""

  plan: Callable  # (scenes [B..], key) -> (actions [B, 4], tree | None)
  score: Callable  # (rgb [B,H,W,3] uint8, mask [B,H,W]) -> [B] the planner's Ψθ
  judge: Callable | None  # the same with the independent judge
  predict: Callable  # (scenes, actions) -> (rgb [B,H,W,3], Ψθ [B])
  plan_rows: Callable | None = None  # (scenes [B..], keys [B]) -> as plan (``run_pool``)


def compile_planner(planner: Planner, config: AgentConfig, judge_fn: ScoreFn | None = None,
                    settings: int | None = None, search_overrides: dict | None = None
                    ) -> Compiled:
  """The jitted pieces (each compiles on its first call); ``plan_rows`` only without
  ``settings``."""
  return Compiled(make_plan_fn(planner, config, settings, search_overrides),
                  make_batch_score(planner.score_fn),
                  None if judge_fn is None else make_batch_score(judge_fn),
                  make_predict(planner.score_fn, config.grid),
                  None if settings is not None else
                  make_plan_fn(planner, config, None, search_overrides, keyed_rows=True))


def _pad_rows(rows: list, b: int) -> list:
  """``rows`` padded to length b with copies of its first entry (masked rows)."""
  return rows + [rows[0]] * (b - len(rows))


def _scores(fn, images: list[np.ndarray], masks: list[np.ndarray], b: int) -> np.ndarray:
  if fn is None:
    return np.full((len(images),), np.nan, np.float32)
  out = fn(np.stack(_pad_rows(images, b)), np.stack(_pad_rows(masks, b)))
  return np.asarray(out)[:len(images)]


class Hooks(NamedTuple):
  """Optional callbacks of ``run_episodes`` (e.g. the notebook keeps the first tree)."""

  on_plan: Callable | None = None  # (step, chunk, scenes [B..], actions [B, 4], tree) -> None
  on_step: Callable | None = None  # () -> None, once per executed move (progress bars)
  on_done: Callable | None = None  # (episode) -> None, once per finished one (run_pool)


def run_episodes(episodes: Sequence[Episode], compiled: Compiled, config: AgentConfig,
                 executor: lowlevel.Executor, key: Array, hooks: Hooks = Hooks()
                 ) -> list[Episode]:
  """Run episodes to their end in lockstep chunks of ``config.batch``.

  Args:
    episodes: fresh ``Episode``s (their ``scene`` is the start); updated in place.
    compiled: ``compile_planner``'s functions.
    config: the agent config.
    executor: ``lowlevel.TeleportExecutor()`` or a physical arm.
    key: PRNG key; chunk i and step t use ``fold_in(fold_in(key, i), t)``.
    hooks: optional callbacks.

  Returns:
    The same episodes, finished.
  """
  for i in range(0, len(episodes), config.batch):
    _run_chunk(list(episodes[i:i + config.batch]), compiled, config, executor,
               jax.random.fold_in(key, i // config.batch), hooks)
  return list(episodes)


def _observe_all(chunk: list[Episode], config: AgentConfig, compiled: Compiled):
  """Render, perceive and score every episode whose state changed; returns
  {episode index: (Observation, PatchScene)} of those still acting. An episode's step is
  the number of its observations before this one."""
  pending = [k for k, e in enumerate(chunk) if e.pending]
  if not pending:
    return {}
  seen = {k: observe(chunk[k].scene, config) for k in pending}
  rgbs = [seen[k][0].rgb for k in pending]
  masks = [seen[k][0].seg > 0 for k in pending]
  psi = _scores(compiled.score, rgbs, masks, config.batch)
  judge = _scores(compiled.judge, rgbs, masks, config.batch)
  acting = {}
  for k, s, j in zip(pending, psi, judge):
    e = chunk[k]
    e.pending = False
    e.final_score, e.judge_score = float(s), float(j)
    e.frames.append(Frame(seen[k][0].rgb if config.keep_frames else None, float(s), float(j),
                          None, None, float("nan")))
    if e.done:  # ended by a failure rule: this was the final observation
      continue
    step = len(e.frames) - 1
    if s >= config.stop:
      e.done, e.tidy = True, True
    elif step >= config.max_steps:
      e.done, e.tidy = True, bool(s >= config.xi)  # tidy, if not as tidy as ``stop``
      e.failure = "" if e.tidy else "step_limit"
    else:
      acting[k] = seen[k]
  return acting


def _run_chunk(chunk: list[Episode], compiled: Compiled, config: AgentConfig,
               executor: lowlevel.Executor, key: Array, hooks: Hooks) -> None:
  """Episode k of the chunk always plans in row k of the batch (so that per-group search
  parameters stay with their episodes); the rows of finished episodes repeat their last
  state and their actions are ignored."""
  for e in chunk:
    e.pending = True
  last: dict[int, PatchScene] = {}
  for step in range(config.max_steps + 1):
    acting = _observe_all(chunk, config, compiled)
    if not acting:
      break
    last.update({k: ps for k, (_, ps) in acting.items()})
    rows = [last.get(k, next(iter(last.values()))) for k in range(len(chunk))]
    scenes = stack(_pad_rows(rows, config.batch))
    actions, tree = compiled.plan(scenes, jax.random.fold_in(key, step))
    predicted = _predict(compiled, scenes, actions)
    if hooks.on_plan is not None:
      hooks.on_plan(step, chunk, scenes, predicted[0], tree)
    _act({k: chunk[k] for k in acting}, acting, *predicted, config, executor, hooks)
  for e in chunk:
    e.out_of_workspace = len(off_workspace(e.scene, config.off_tolerance))


def run_pool(episodes: Sequence[Episode], compiled: Compiled, config: AgentConfig,
             executor: lowlevel.Executor, key: Array, hooks: Hooks = Hooks()
             ) -> list[Episode]:
  """Run episodes to their end on ``config.batch`` rows, each row taken by the next
  waiting episode as soon as its own ends, so no row plans for a finished episode while
  others wait (``run_episodes``' lockstep chunks idle until their longest episode ends).

  Episode i's t-th plan uses the key ``fold_in(fold_in(key, i), t)`` in
  ``compiled.plan_rows``: its course depends on its scene and that key, not on its row,
  the batch or the other episodes (up to the rounding of batched network calls).

  Args:
    episodes: fresh ``Episode``s (their ``scene`` is the start); updated in place.
    compiled: ``compile_planner``'s functions, with ``plan_rows``.
    config: the agent config; ``batch`` rows.
    executor: ``lowlevel.TeleportExecutor()`` or a physical arm.
    key: PRNG key.
    hooks: optional callbacks; ``on_plan`` gets the plan count and the rows' episodes.

  Returns:
    The same episodes, finished.
  """
  if compiled.plan_rows is None:
    raise AgentError("run_pool needs compile_planner(...) without settings (plan_rows)")
  b = config.batch
  episodes = list(episodes)
  waiting = list(range(len(episodes)))[::-1]
  rows: list[int | None] = [None] * b
  for e in episodes:
    e.pending = True
  plans = 0
  while True:
    acting: dict[int, tuple] = {}  # row -> (Observation, PatchScene) of its episode now
    while True:
      for r in range(b):
        if rows[r] is None and waiting:
          rows[r] = waiting.pop()
      fresh = [r for r in range(b) if rows[r] is not None and r not in acting]
      seen = _observe_all([episodes[rows[r]] for r in fresh], config, compiled)
      for k, r in enumerate(fresh):
        if k in seen:
          acting[r] = seen[k]
        else:  # ended: the row is free
          episodes[rows[r]].out_of_workspace = len(off_workspace(episodes[rows[r]].scene,
                                                                 config.off_tolerance))
          if hooks.on_done is not None:
            hooks.on_done(episodes[rows[r]])
          rows[r] = None
      if not (waiting and None in rows):
        break
    if not acting:
      return episodes
    pad = next(iter(acting.values()))[1]
    scenes = stack([acting[r][1] if r in acting else pad for r in range(b)])
    ids = np.array([rows[r] if r in acting else 0 for r in range(b)], np.int32)
    steps = np.array([len(episodes[rows[r]].frames) - 1 if r in acting else 0
                      for r in range(b)], np.int32)
    actions, tree = compiled.plan_rows(scenes, _episode_keys(key, ids, steps))
    predicted = _predict(compiled, scenes, actions)
    if hooks.on_plan is not None:
      hooks.on_plan(plans, [None if i is None else episodes[i] for i in rows], scenes,
                    predicted[0], tree)
    plans += 1
    _act({r: episodes[rows[r]] for r in acting}, acting, *predicted, config, executor, hooks)


@jax.jit
def _episode_keys(key: Array, ids: Array, steps: Array) -> Array:
  """[B] keys: ``fold_in(fold_in(key, ids[b]), steps[b])``, episode ids[b]'s plan steps[b]."""
  return jax.vmap(lambda i, t: jax.random.fold_in(jax.random.fold_in(key, i), t))(ids, steps)


def _predict(compiled: Compiled, scenes: PatchScene, actions: Array):
  """(actions [B, 4], predicted rgb [B, H, W, 3], predicted Ψθ [B]) as numpy arrays."""
  pred_rgb, pred_psi = compiled.predict(scenes, actions)
  return np.asarray(actions), np.asarray(pred_rgb), np.asarray(pred_psi)


def _act(episodes: dict[int, Episode], acting: dict[int, tuple], actions: np.ndarray,
         pred_rgb: np.ndarray, pred_psi: np.ndarray, config: AgentConfig,
         executor: lowlevel.Executor, hooks: Hooks) -> None:
  """Each acting row's episode plays its row's move, or stops (``no_gain``)."""
  for r, e in episodes.items():
    if no_gain(e.final_score, float(pred_psi[r]), e.steps, config):
      e.done, e.tidy = True, True
      continue
    _execute(e, acting[r][0], actions[r], pred_rgb[r], float(pred_psi[r]), config, executor)
    if hooks.on_step is not None:
      hooks.on_step()


def no_gain(score: float, predicted: float, steps: int, config: AgentConfig) -> bool:
  """Whether an episode that has made ``steps`` moves, on a table scoring ``score``
  (already >= ξ), stops instead of playing its last move, one predicted to score
  ``predicted`` no higher (``AgentConfig.stop_on_no_gain``).

  With ``stop_xi`` above ξ the search keeps looking for a tidier table, and its most
  visited move may promise less than the table has now: chosen for what could follow it,
  which is sound while moves remain. The last move has nothing to follow it. (Stopping at
  every such move instead was measured: 4.75 steps instead of 7.05, but 18 of 20 tables
  judged tidy instead of 19, stopped at 0.87 where later searches found 0.95.)"""
  return (config.stop_on_no_gain and steps == config.max_steps - 1 and score >= config.xi
          and predicted <= score)


def _execute(e: Episode, obs, action: np.ndarray, pred_rgb: np.ndarray, pred_psi: float,
             config: AgentConfig, executor: lowlevel.Executor) -> None:
  """Carry out one chosen move of one episode and apply the failure rules."""
  if action[0] < 0:  # no valid action anywhere: a terminal state that is not tidy
    e.done, e.failure = True, "no_valid_action"
    return
  a = tuple(int(v) for v in action)
  e.frames[-1] = e.frames[-1]._replace(
      action=a, predicted=to_uint8(pred_rgb) if config.keep_frames else None,
      predicted_score=pred_psi)
  e.steps += 1
  e.pending = True
  try:
    avoid = e.missed.get(a[0], ()) if config.grasp_retry else ()
    plan = action_to_plan(obs, a, config, avoid)
  except lowlevel.PlanError:
    e.reports.append(None)
    return
  e.scene, report = executor.execute(e.scene, plan)
  e.reports.append(report)
  if report.grasp_missed:
    e.missed.setdefault(a[0], []).append(plan.grasp)
  broken = failures(e.scene, config.off_tolerance, config.overlap_tolerance)
  if broken.overlap or report.collision:
    e.collisions += 1
  if broken.off:
    e.done, e.failure = True, "off_workspace"
  elif broken.overlap:
    e.done, e.failure = True, "overlap"


# ------------------------------------------------------------------- looking at a tree


class BranchNode(NamedTuple):
  """One node along a branch of a searched tree."""

  node: int  # node index in the tree
  depth: int
  action: tuple[int, int, int, int] | None  # the move from the parent (None at the root)
  visits: int  # N(s, a) of the edge into the node (N(s) at the root)
  mean_value: float  # Q(s, a) / N(s, a) of that edge (NaN at the root)
  leaf_value: float  # the node's own (1 - λ)Ψ + λz when it was made
  poses: np.ndarray  # [N, 3] the node's state


def _tree_row(tree, b: int):
  return jax.tree.map(lambda x: np.asarray(x[b]), tree)


def tree_summary(tree, b: int = 0) -> dict:
  """Visits and values per depth of tree ``b`` of a batched ``tsjax.mcts.Tree``.

  Returns:
    {"nodes": [per depth], "visits": [sum of N(s) per depth], "mean_value": [mean leaf
    value per depth], "mean_q": [visit-weighted mean Q(s, a)/N(s, a) of the edges into
    each depth], "root_visits": [C] N(root, a), "root_q": [C] Q/N of the root's edges},
    lists indexed by depth 0 .. max depth reached.
  """
  t = _tree_row(tree, b)
  used = t.parent != mcts.NO_PARENT
  used[0] = True
  depth = t.depth
  out = {"nodes": [], "visits": [], "mean_value": [], "mean_q": []}
  for d in range(int(depth[used].max()) + 1):
    at = used & (depth == d)
    out["nodes"].append(int(at.sum()))
    out["visits"].append(int(t.visits[at].sum()))
    out["mean_value"].append(float(t.value[at].mean()) if d else float("nan"))
    edge_n = t.child_visits[used & (depth == d - 1)] if d else np.zeros((0,))
    edge_q = t.child_value_sum[used & (depth == d - 1)] if d else np.zeros((0,))
    n = edge_n.sum()
    out["mean_q"].append(float(edge_q.sum() / n) if n else float("nan"))
  root_n = t.child_visits[0]
  out["root_visits"] = root_n.tolist()
  out["root_q"] = np.where(root_n > 0, t.child_value_sum[0] / np.maximum(root_n, 1),
                           np.nan).tolist()
  return out


def best_branch(tree, b: int = 0, first: int | None = None) -> list[BranchNode]:
  """The principal variation of tree ``b``: from the root (or from the root's candidate
  ``first``), the most visited expanded child at every node, down to a leaf."""
  t = _tree_row(tree, b)
  path = [BranchNode(0, 0, None, int(t.visits[0]), float("nan"), float(t.value[0]),
                     t.poses[0])]
  node, cand = 0, first
  while True:
    children = t.child_index[node]
    visits = np.where(children >= 0, t.child_visits[node], -1)
    if cand is None:
      if visits.max() <= 0:
        break
      cand = int(np.argmax(visits))
    child = int(children[cand])
    if child < 0:
      break
    n = int(t.child_visits[node, cand])
    path.append(BranchNode(child, int(t.depth[child]),
                           tuple(int(v) for v in t.child_action[node, cand]), n,
                           float(t.child_value_sum[node, cand] / max(n, 1)),
                           float(t.value[child]), t.poses[child]))
    node, cand = child, None
  return path


def top_branches(tree, b: int = 0, k: int = 3) -> list[list[BranchNode]]:
  """The ``best_branch`` through each of the root's ``k`` most visited candidates."""
  t = _tree_row(tree, b)
  visits = np.where(t.child_index[0] >= 0, t.child_visits[0], -1)
  order = [int(c) for c in np.argsort(-visits, kind="stable")[:k] if visits[c] > 0]
  return [best_branch(tree, b, c) for c in order]


def branch_images(scene: PatchScene, branches: Sequence[Sequence[BranchNode]],
                  score_fn: ScoreFn, grid: tuple[int, int] = camera.DEFAULT_GRID):
  """[(images [L, H, W, 3] uint8, Ψθ [L])] of the composites of each branch's states, all
  branches in one jitted call."""
  poses = jnp.asarray(np.stack([n.poses for b in branches for n in b]))

  @jax.jit
  def paint_and_score(poses):
    rgb, mask = jax.vmap(lambda p: dynamics.composite(scene, p, None, grid))(poses)
    return rgb, score_fn(rgb, mask)

  rgb, psi = paint_and_score(poses)
  rgb, psi = to_uint8(rgb), np.asarray(psi)
  out, start = [], 0
  for b in branches:
    out.append((rgb[start:start + len(b)], psi[start:start + len(b)]))
    start += len(b)
  return out


def prior_top_actions(prior_fn: PriorFn, scene: PatchScene, k: int = 5):
  """The policy's ``k`` most likely valid actions at the observed state:
  [(action (o, row, col, bin), probability)]."""
  batched = stack([scene])
  logits = np.asarray(prior_fn(batched, batched.poses)[0], np.float64)
  flat = logits.reshape(-1)
  ok = flat > MASKED / 2
  p = np.zeros_like(flat)
  p[ok] = np.exp(flat[ok] - flat[ok].max())
  p /= p.sum()
  top = np.argsort(-p, kind="stable")[:k]
  return [(tuple(int(v) for v in np.unravel_index(i, logits.shape)), float(p[i]))
          for i in top if p[i] > 0]
