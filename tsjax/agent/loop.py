"""The closed loop: observe -> plan -> execute -> re-observe (paper §V, §VI-B, Fig. 8).

B episodes advance together on B rows: ``run_pool`` gives a row to the next waiting
episode as soon as its own ends (the evaluation's way), ``run_episodes`` runs lockstep
chunks (the sweeps', whose rows carry per-group search parameters). At each step every
unfinished episode is rendered, perceived (``tsjax.perception.observe``) and scored; one
batched planning call (``tsjax.agent.planners``) chooses an action for all of them (idle
rows are ignored), and each action is turned into a pick-and-place by the low-level
planner (``tsjax.robot.plan_action``: the cell centre and the bin's major-axis yaw
through ``tsjax.camera``) and executed (teleport or a simulated Panda). An episode ends
when the planner's scorer gives Ψθ ≥ ξ (success if nothing failed; ``AgentConfig.plan.stop_xi``
can ask for more before it stops), when a failure rule fires (``tsjax.agent.rules``: an
object off the workspace, objects overlapping), or after ``max_steps`` moves. With
``stop_xi`` above ξ, a table already tidy (Ψθ ≥ ξ) is not moved a last time by a move
predicted to score no higher than the table does (``no_gain``).

Per step an episode keeps the observed frame with its scores and the predicted frame of
the chosen action (``dynamics.composite`` of the planned poses) with the planner's score,
as in the paper's Fig. 8 (``tsjax.agent.episode``: ``Episode``, ``Frame`` and the results
JSON's episode record).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import numpy as np

from tsjax import hands, mcts, perception, planning_state, render, robot
from tsjax.agent.config import AgentConfig, AgentError
from tsjax.agent.episode import Episode, Frame
from tsjax.agent.planners import Compiled
from tsjax.agent.rules import failures
from tsjax.mcts.inspect import to_uint8
from tsjax.types import Action, Array, PatchScene
from tsjax.world.bounds import off_workspace
from tsjax.world.scene import Scene


# --------------------------------------------------------------------------- observation


def planner_config(config: AgentConfig) -> robot.PlannerConfig:
  """The low-level planner's constants the loop plans every pick-and-place with."""
  return robot.PlannerConfig(place_check=config.place_check,
                             depth_axis=config.plan.depth_axis)


def observe(scene: Scene, config: AgentConfig):
  """Render ``scene`` and perceive it: (Observation, PatchScene). With the search's
  ``hand_check``, the PatchScene carries every object's grasp footprint
  (``tsjax.hands.with_hands``, with the grasps the low-level planner would pick)."""
  obs = render.render(scene, config.size, config.renderer)
  ps = perception.observe(obs.rgb, obs.seg, config.max_objects, config.num_bins,
                          config.patch, config.grid,
                          depth=obs.depth if config.plan.depth_axis else None)
  if config.search.hand_check:
    ps = hands.with_hands(ps, obs.seg, obs.depth, planner_config(config),
                          config.plan.depth_axis)
  return obs, planning_state.compact(ps) if config.compact else ps


def stack(scenes: Sequence[PatchScene]) -> PatchScene:
  """B PatchScenes -> one batched PatchScene (leading axis B on every field; patches padded
  to the largest side, ``planning_state.stack``)."""
  return planning_state.stack(list(scenes))


STUCK_AFTER_MISSES = 2  # missed grasps of one object before the loop gives it up
STUCK_MOVED_PIXELS = 2.0  # a stuck object seen this far (its mask centroid) from where it
#                           was is tried again


def mask_centre(seg: np.ndarray, obj: int) -> tuple[float, float]:
  """(row, col) centroid of object ``obj``'s mask (segmentation id obj + 1); NaN if hidden."""
  rows, cols = np.nonzero(np.asarray(seg) == obj + 1)
  if rows.size == 0:
    return (math.nan, math.nan)
  return (float(rows.mean()), float(cols.mean()))


def unstick(e: Episode, seg: np.ndarray) -> None:
  """Forget the stuck objects of ``e`` now seen ``STUCK_MOVED_PIXELS`` or more from where
  they were (pushed by another move, say): from there the arm may reach them."""
  for obj, (r0, c0) in list(e.stuck.items()):
    r, c = mask_centre(seg, obj)
    if not math.hypot(r - r0, c - c0) < STUCK_MOVED_PIXELS:  # moved, or hidden (NaN)
      del e.stuck[obj]


def action_to_plan(obs, action, config: AgentConfig, avoid=()) -> robot.PlacePlan:
  """(object, row, col, bin) -> the low-level pick-and-place plan (paper §V-B), avoiding
  the grasps ``avoid`` (``robot.same_grasp``)."""
  a = Action(*(int(v) for v in action))
  return robot.plan_action(obs.seg, obs.depth, a, config.num_bins, config.grid,
                           planner_config(config), avoid)


# ----------------------------------------------------------------------------- the loop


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
                 executor: robot.Executor, key: Array, hooks: Hooks = Hooks()
                 ) -> list[Episode]:
  """Run episodes to their end in lockstep chunks of ``config.batch``.

  Args:
    episodes: fresh ``Episode``s (their ``scene`` is the start); updated in place.
    compiled: ``compile_planner``'s functions.
    config: the agent config.
    executor: ``robot.TeleportExecutor()`` or a physical arm.
    key: PRNG key; chunk i and step t use ``fold_in(fold_in(key, i), t)``. Or G keys
      [G, 2], each folded alike, for a plan whose rows fall into G key groups
      (``agent.make_plan_fn`` with settings: a sweep over K keeps each K's keys).
    hooks: optional callbacks.

  Returns:
    The same episodes, finished.
  """
  for i in range(0, len(episodes), config.batch):
    _run_chunk(list(episodes[i:i + config.batch]), compiled, config, executor,
               fold_in(key, i // config.batch), hooks)
  return list(episodes)


def fold_in(key: Array, data: int) -> Array:
  """``jax.random.fold_in`` of one key [2], or of each of G keys [G, 2]."""
  if np.ndim(key) == 1:
    return jax.random.fold_in(key, data)
  return _fold_each(key, data)


@jax.jit
def _fold_each(keys: Array, data: Array) -> Array:
  return jax.vmap(lambda k: jax.random.fold_in(k, data))(keys)


def _observe_all(chunk: list[Episode], config: AgentConfig, compiled: Compiled):
  """Render, perceive and score every episode whose state changed (the judge grades a
  render of its own when ``config.judge_renderer`` differs from ``config.renderer``); returns
  {episode index: (Observation, PatchScene)} of those still acting. An episode's step is
  the number of its observations before this one."""
  pending = [k for k, e in enumerate(chunk) if e.pending]
  if not pending:
    return {}
  seen = {k: observe(chunk[k].scene, config) for k in pending}
  if config.search.hand_check:
    for k, (obs, ps) in seen.items():
      unstick(chunk[k], obs.seg)
      seen[k] = (obs, hands.without(ps, set(chunk[k].stuck)))
  rgbs = [seen[k][0].rgb for k in pending]
  masks = [seen[k][0].seg > 0 for k in pending]
  psi = _scores(compiled.score, rgbs, masks, config.batch)
  if compiled.judge is not None and config.judge_renderer not in (None, config.renderer):
    graded = [render.render(chunk[k].scene, config.size, config.judge_renderer)
              for k in pending]
    rgbs, masks = [o.rgb for o in graded], [o.seg > 0 for o in graded]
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
               executor: robot.Executor, key: Array, hooks: Hooks) -> None:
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
    actions, tree = compiled.plan(scenes, fold_in(key, step))
    actions, planned = placeable({k: chunk[k] for k in acting}, acting, actions, tree, config)
    predicted = _predict(compiled, scenes, actions)
    if hooks.on_plan is not None:
      hooks.on_plan(step, chunk, scenes, predicted[0], tree)
    _act({k: chunk[k] for k in acting}, acting, *predicted, config, executor, hooks, planned)
  for e in chunk:
    e.out_of_workspace = len(off_workspace(e.scene, config.off_tolerance))


def run_pool(episodes: Sequence[Episode], compiled: Compiled, config: AgentConfig,
             executor: robot.Executor, key: Array, hooks: Hooks = Hooks(),
             ids: Sequence[int] | None = None) -> list[Episode]:
  """Run episodes to their end on ``config.batch`` rows, each row taken by the next
  waiting episode as soon as its own ends, so no row plans for a finished episode while
  others wait (``run_episodes``' lockstep chunks idle until their longest episode ends).

  Episode i's t-th plan uses the key ``fold_in(fold_in(key, ids[i]), t)`` in
  ``compiled.plan_rows``: its course depends on its scene and that key, not on its row,
  the batch or the other episodes (up to the rounding of batched network calls), so a
  share of a list of episodes run with their indices in it as ``ids`` plays as in the
  whole list.

  Args:
    episodes: fresh ``Episode``s (their ``scene`` is the start); updated in place.
    compiled: ``compile_planner``'s functions, with ``plan_rows``.
    config: the agent config; ``batch`` rows.
    executor: ``robot.TeleportExecutor()`` or a physical arm.
    key: PRNG key.
    hooks: optional callbacks; ``on_plan`` gets the plan count and the rows' episodes.
    ids: each episode's key index (default 0, 1, 2, ...).

  Returns:
    The same episodes, finished.
  """
  if compiled.plan_rows is None:
    raise AgentError("run_pool needs compile_planner(...) without settings (plan_rows)")
  b = config.batch
  episodes = list(episodes)
  key_ids = list(range(len(episodes))) if ids is None else [int(i) for i in ids]
  if len(key_ids) != len(episodes):
    raise AgentError(f"run_pool: {len(key_ids)} ids for {len(episodes)} episodes")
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
    ids_b = np.array([key_ids[rows[r]] if r in acting else 0 for r in range(b)], np.int32)
    steps = np.array([len(episodes[rows[r]].frames) - 1 if r in acting else 0
                      for r in range(b)], np.int32)
    actions, tree = compiled.plan_rows(scenes, _episode_keys(key, ids_b, steps))
    actions, planned = placeable({r: episodes[rows[r]] for r in acting}, acting, actions,
                                 tree, config)
    predicted = _predict(compiled, scenes, actions)
    if hooks.on_plan is not None:
      hooks.on_plan(plans, [None if i is None else episodes[i] for i in rows], scenes,
                    predicted[0], tree)
    plans += 1
    _act({r: episodes[rows[r]] for r in acting}, acting, *predicted, config, executor, hooks,
         planned)


@jax.jit
def _episode_keys(key: Array, ids: Array, steps: Array) -> Array:
  """[B] keys: ``fold_in(fold_in(key, ids[b]), steps[b])``, episode ids[b]'s plan steps[b]."""
  return jax.vmap(lambda i, t: jax.random.fold_in(jax.random.fold_in(key, i), t))(ids, steps)


def _plan(obs, action, e: Episode, config: AgentConfig) -> robot.PlacePlan | None:
  """The low-level plan of ``action`` in episode ``e`` (avoiding the grasps that missed
  its object, with ``grasp_retry``); None if the planner cannot plan it."""
  avoid = e.missed.get(int(action[0]), ()) if config.grasp_retry else ()
  try:
    return action_to_plan(obs, action, config, avoid)
  except robot.PlanError:
    return None


def _clears(plan: robot.PlacePlan | None) -> bool:
  """Whether ``plan``'s hand comes down on no other object (some grasp's
  ``PlacePlan.hand_clearance`` >= 0; NaN: not measured)."""
  return plan is not None and not plan.hand_clearance < 0.0


def placeable(episodes: dict[int, Episode], acting: dict[int, tuple], actions,
              tree, config: AgentConfig) -> tuple[np.ndarray, dict]:
  """``actions`` [B, 4], each acting row's move replaced, where the low-level planner finds
  no grasp whose hand clears its place, by the best of its root's candidates
  (``mcts.root_moves``, the search's final-move order) whose hand does; kept if none does.
  Also {row: the plan of its move} for the rows it planned (``_execute`` reuses them).

  The search's hand check (``SearchConfig.hand_check``) tests the fingers' footprint
  against the other objects' masks; the place check also tests the palm, 4 cm above
  the grasp point and 21 cm long, against their heights: a knife placed beside a 19 cm
  pitcher passes the first and fails the second (the PyBullet Panda's hand knocked it).
  Only with the hand check and the planner's ``place_check``, on searched trees."""
  actions, plans = np.array(actions), {}
  if not (config.search.hand_check and planner_config(config).place_check) or tree is None:
    return actions, plans
  ranked = None
  for r, e in episodes.items():
    obs = acting[r][0]
    if actions[r, 0] < 0:
      continue
    plans[r] = _plan(obs, actions[r], e, config)
    if _clears(plans[r]):
      continue
    if ranked is None:
      ranked = tuple(np.asarray(x) for x in mcts.root_moves(tree, config.search.final_move))
    for cand, ok in zip(*(x[r] for x in ranked)):
      if not ok or np.array_equal(cand, actions[r]):
        continue
      plan = _plan(obs, cand, e, config)
      if _clears(plan):
        actions[r], plans[r] = cand, plan
        break
  return actions, plans


def _predict(compiled: Compiled, scenes: PatchScene, actions: Array):
  """(actions [B, 4], predicted rgb [B, H, W, 3], predicted Ψθ [B]) as numpy arrays."""
  pred_rgb, pred_psi = compiled.predict(scenes, actions)
  return np.asarray(actions), np.asarray(pred_rgb), np.asarray(pred_psi)


def _act(episodes: dict[int, Episode], acting: dict[int, tuple], actions: np.ndarray,
         pred_rgb: np.ndarray, pred_psi: np.ndarray, config: AgentConfig,
         executor: robot.Executor, hooks: Hooks, plans: dict | None = None) -> None:
  """Each acting row's episode plays its row's move, or stops (``no_gain``); ``plans``:
  {row: its move's plan} where ``placeable`` made one."""
  plans = plans or {}
  for r, e in episodes.items():
    if no_gain(e.final_score, float(pred_psi[r]), e.steps, config):
      e.done, e.tidy = True, True
      continue
    _execute(e, acting[r][0], actions[r], pred_rgb[r], float(pred_psi[r]), config, executor,
             plans.get(r))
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
             config: AgentConfig, executor: robot.Executor,
             plan: robot.PlacePlan | None = None) -> None:
  """Carry out one chosen move of one episode and apply the failure rules; ``plan``: the
  move's low-level plan if already made (``placeable``), else it is planned here."""
  if action[0] < 0:  # no valid action anywhere: a terminal state that is not tidy
    e.done, e.failure = True, "no_valid_action"
    return
  a = tuple(int(v) for v in action)
  e.frames[-1] = e.frames[-1]._replace(
      action=a, predicted=to_uint8(pred_rgb) if config.keep_frames else None,
      predicted_score=pred_psi)
  e.steps += 1
  e.pending = True
  plan = _plan(obs, a, e, config) if plan is None else plan
  if plan is None:
    e.reports.append(None)
    return
  e.scene, report = executor.execute(e.scene, plan)
  e.reports.append(report)
  if report.grasp_missed:
    e.missed.setdefault(a[0], []).append(plan.grasp)
  # Nothing moved, so the same plan would fail again; or a second grasp missed it.
  if (report.reason in ("ik_failed", "no_grasp")
      or len(e.missed.get(a[0], ())) >= STUCK_AFTER_MISSES):
    e.stuck[a[0]] = mask_centre(obs.seg, a[0])
  broken = failures(e.scene, config.off_tolerance, config.overlap_tolerance)
  if broken.overlap or report.collision:
    e.collisions += 1
  if broken.off:
    e.done, e.failure = True, "off_workspace"
  elif broken.overlap:
    e.done, e.failure = True, "overlap"
