"""Closed-loop evaluation (paper §VI-B, Table II): the scenarios, every method's episodes on
them, the ``evaluate_run`` driver behind ``experiments.evaluate``, one scene tidied with
its frames (``experiments.tidy``), and one planning step to look at (the notebook).

The episode records are summarized by ``tsjax.eval.metrics`` and written by
``tsjax.eval.report``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
from tqdm.auto import tqdm

from tsjax import agent, lowlevel, mcts, names
from tsjax import config as config_lib
from tsjax import run as run_lib
from tsjax import scenarios as scenarios_lib
from tsjax.eval import networks as networks_lib
from tsjax.eval.errors import EvaluationError
from tsjax.eval.metrics import results
from tsjax.eval.networks import Networks
from tsjax.eval.options import (DEFAULT_BATCH, DEFAULT_SCENARIOS, DEFAULT_SIMULATIONS,
                                candidates_for, check_search_options, parse_names)
from tsjax.nn import checkpoint
from tsjax.world import physics, spec

# names.EXECUTORS -> the kind of ``lowlevel.make_executor``
EXECUTOR_KIND = {"teleport": "teleport", "panda": "pybullet", "mujoco": "mujoco"}


def input_errors() -> tuple[type[Exception], ...]:
  """The exception types that mean bad input (one-line message, exit 2 in the CLIs)."""
  errors = [EvaluationError, agent.AgentError, scenarios_lib.ScenarioError, spec.SpecError,
            run_lib.RunError, config_lib.ConfigError, checkpoint.CheckpointError]
  if networks_lib.iql is not None:
    errors.append(networks_lib.iql.PolicyError)
  return tuple(errors)


def sampled_episodes(envs: Sequence[str], count: int, seed: int, scenario_config=None):
  """Fresh ``agent.Episode``s of ``count`` sampled scenarios per environment."""
  cfg = scenario_config or scenarios_lib.ScenarioConfig()
  return [agent.Episode(s.name, s.env, s.scene)
          for env in envs for s in scenarios_lib.scenarios(seed, env, count, cfg)]


def file_episodes(path: str, max_objects: int | None = None):
  """Fresh ``agent.Episode``s of the scenes of a scene-spec file, settled with physics.

  Raises:
    SpecError: a bad file (the one-line message of ``tsjax.world.spec``).
  """
  scenes = spec.load_scenes(path, max_objects=max_objects or spec.DEFAULT_MAX_OBJECTS)
  base = os.path.basename(os.fspath(path))
  return [agent.Episode(f"{base}#{k}", s.environment, physics.settle(s))
          for k, s in enumerate(scenes)]


def copy_episodes(episodes):
  """Fresh ``agent.Episode``s from the starts of ``episodes``."""
  return [agent.Episode(e.name, e.env, e.scene) for e in episodes]


def progress_bar(total: int, enabled: bool, desc: str, unit: str = "episode"):
  """A tqdm bar over ``total`` units, or None."""
  if not enabled:
    return None
  return tqdm(total=total, desc=desc, unit=unit, leave=False)


def evaluate_run(run_dir: str, envs: str | Sequence[str] = "all",
                 scenarios: int = DEFAULT_SCENARIOS,
                 scenes_file: str | None = None, methods: str | Sequence[str] = "all",
                 simulations: int = DEFAULT_SIMULATIONS, batch: int = DEFAULT_BATCH,
                 max_steps: int = names.MAX_STEPS, executor: str = "teleport", seed: int = 0,
                 progress: bool = True, keep_frames: bool = False,
                 networks: Networks | None = None, stop_xi: float | None = None,
                 fallback: str | None = None, clearance: int = 0,
                 root_samples: int = 0, pessimism: float = 0.0,
                 place_check: bool = True, grasp_retry: bool = True,
                 leaves_per_step: int = 1, allow_noop: bool = True,
                 final_move: str = "visits", c: float = 1.0, lam: float = 0.3,
                 depth_axis: bool = False) -> dict:
  """Closed-loop evaluation of a run (paper §VI-B, Table II): every method on the same
  scenarios.

  Args:
    run_dir: a run folder of ``experiments.train`` (scorer.ckpt, scorer_binary.ckpt,
      judge.ckpt, policy.ckpt).
    envs: "all", a comma-separated string or a sequence of environment names.
    scenarios: sampled scenarios per environment (ignored with ``scenes_file``).
    scenes_file: a scene-spec JSON file whose scenes replace the sampled ones.
    methods: "all", a comma-separated string or a sequence of method names.
    simulations: K per search; batch: rows of the batched search (``agent.run_pool``);
      max_steps: moves per episode.
    leaves_per_step: W leaves per tree per search step (``AgentConfig``; W divides K).
    allow_noop: the searches may play a move that leaves its object where it is
      (``AgentConfig``; False masks those moves).
    final_move: the move played from each searched tree: "visits" (the paper), "value"
      or "max" (``AgentConfig``).
    c, lam: the search's UCT constant (Eq. 6) and rollout weight λ (Eq. 7).
    depth_axis: each object's rotation axis is its footprint's ellipse, from depth
      (``AgentConfig``); else its mask's.
    executor: "teleport", "panda" (PyBullet Franka Panda) or "mujoco".
    seed: scenario sampling and search keys.
    progress: tqdm bars.
    keep_frames: keep per-step images in memory (not written to the JSON).
    networks: preloaded ``Networks`` of ``run_dir``.
    stop_xi: episodes stop once the planner's Ψθ reaches this (None: ξ, the paper);
      success is still Ψθ >= ξ at the end.
    fallback: with an arm, "teleport" moves the objects it finds no grasp for
      (``lowlevel.make_executor``); None reports them as missed grasps.
    clearance: pixels every planned placement keeps free from other objects and the
      workspace's edge (``AgentConfig``).
    root_samples: prior draws scored at each search's root (``AgentConfig``; 0: off).
    pessimism: κ of the planner's ensemble score, mean - κ·std (``Networks``; 0: the mean).
    place_check: the arms' grasps are chosen so that the hand clears the other objects at
      the place (``AgentConfig``; no effect on the teleport executor).
    grasp_retry: a grasp that missed an object is not planned for it again
      (``AgentConfig``; no effect on the teleport executor).

  Returns:
    The results JSON object: {"summary", "episodes", "notes", "config"}.

  Raises:
    The types of ``input_errors()`` on bad input, before any episode runs.
  """
  env_list = parse_names(envs, names.ENVIRONMENTS, "environment")
  method_list = parse_names(methods, names.METHODS, "method")
  if scenarios < 1:
    raise EvaluationError(f"--scenarios must be >= 1, got {scenarios}")
  if simulations < 2 or batch < 1 or max_steps < 1:
    raise EvaluationError("need K >= 2, batch >= 1 and max steps >= 1")
  if leaves_per_step < 1 or simulations % leaves_per_step:
    raise EvaluationError(f"--W must be >= 1 and divide --K {simulations}, got {leaves_per_step}")
  if executor not in names.EXECUTORS:
    raise EvaluationError(f"unknown executor {executor!r} (known: {', '.join(names.EXECUTORS)})")
  if not pessimism >= 0:
    raise EvaluationError(f"--pessimism must be >= 0, got {pessimism}")
  check_search_options((simulations,), root_samples, stop_xi, clearance, final_move)
  if not c >= 0 or not 0.0 <= lam <= 1.0:
    raise EvaluationError(f"need --c >= 0 and --lam in [0, 1], got c={c:g}, lam={lam:g}")
  if fallback not in (None, "teleport"):
    raise EvaluationError(f"unknown fallback {fallback!r} (known: teleport)")
  if not os.path.isdir(run_dir):
    raise EvaluationError(f"{run_dir}: no such run folder (make one with "
                          "python -m experiments.train)")
  if scenes_file is not None:
    episodes = file_episodes(scenes_file)
  else:
    episodes = sampled_episodes(env_list, scenarios, seed)
  nets = networks or Networks(run_dir, pessimism)
  if nets.pessimism != pessimism:
    raise EvaluationError(f"--pessimism {pessimism:g} differs from the preloaded networks' "
                          f"{nets.pessimism:g}")
  method_list = nets.methods(method_list)
  n_obj = max(len(e.scene.objects) for e in episodes)
  cfg = nets.agent_config(max_steps=max_steps, batch=min(batch, len(episodes)),
                          simulations=simulations, candidates=candidates_for(simulations),
                          leaves_per_step=leaves_per_step, allow_noop=allow_noop,
                          max_objects=n_obj, keep_frames=keep_frames, stop_xi=stop_xi,
                          clearance=clearance, root_samples=root_samples,
                          place_check=place_check, grasp_retry=grasp_retry,
                          final_move=final_move, depth_axis=depth_axis)
  notes = list(nets.notes)
  records = []
  kind = EXECUTOR_KIND[executor]
  runner = lowlevel.make_executor(kind, fallback=None if kind == "teleport" else fallback)
  key = jax.random.PRNGKey(seed)
  try:
    for method in method_list:
      # Each method's key is fixed by its name, not by the other methods in the command.
      eps = run_method(nets, method, episodes, cfg, runner,
                       jax.random.fold_in(key, names.METHODS.index(method)), progress, (c, lam))
      records += [e.record(method, cfg.xi) for e in eps]
  finally:
    if hasattr(runner, "close"):
      runner.close()
  config = {"run": os.fspath(run_dir), "envs": list(env_list), "methods": list(method_list),
            "scenarios": None if scenes_file else scenarios, "scenes_file": scenes_file,
            "K": simulations, "W": leaves_per_step, "batch": cfg.batch, "max_steps": max_steps,
            "executor": executor, "fallback": fallback, "clearance": clearance,
            "root_samples": root_samples, "pessimism": pessimism,
            "place_check": place_check, "grasp_retry": grasp_retry,
            "allow_noop": allow_noop, "final_move": final_move, "c": c, "lam": lam,
            "depth_axis": depth_axis,
            "seed": seed,
            "xi": cfg.xi,
            "stop_xi": cfg.stop, "stop_on_no_gain": cfg.stop_on_no_gain,
            "size": list(cfg.size),
            "grid": list(cfg.grid), "num_bins": cfg.num_bins}
  return results(records, notes=notes, config=config)


def run_method(nets: Networks, method: str, episodes, cfg, runner, key, progress: bool = False,
               c_lam: tuple[float, float] = (1.0, 0.3)):
  """Fresh copies of ``episodes`` run to their end with one method on ``cfg.batch`` rows
  (``agent.run_pool``: episode i's course depends on its scene and ``key`` alone), its
  searches with UCT constant and λ ``c_lam`` (λ = 0: no rollouts, ``agent.make_plan_fn``);
  returns them."""
  planner = agent.make_planner(method, nets.score_fn(method), nets.policy, cfg,
                               mcts.SearchParams(*c_lam))
  compiled = agent.compile_planner(planner, cfg, nets.judge)
  eps = copy_episodes(episodes)
  bar = progress_bar(len(eps), progress, method)
  hooks = agent.Hooks(on_done=None if bar is None else (lambda _: bar.update(1)))
  agent.run_pool(eps, compiled, cfg, runner, key, hooks)
  if bar is not None:
    bar.close()
  return eps


def tidy_scene(run_dir: str, scene_file: str, method: str = "tsmcts",
               simulations: int = DEFAULT_SIMULATIONS, max_steps: int = names.MAX_STEPS,
               executor: str = "teleport", seed: int = 0, index: int = 0,
               networks: Networks | None = None):
  """One episode on scene ``index`` of a scene-spec file, with every frame kept
  (``experiments.tidy``). Returns (episode, notes).

  Raises:
    The types of ``input_errors()`` on bad input.
  """
  if method not in names.METHODS:
    raise EvaluationError(f"unknown method {method!r} (known: {', '.join(names.METHODS)})")
  if executor not in names.EXECUTORS:
    raise EvaluationError(f"unknown executor {executor!r} (known: {', '.join(names.EXECUTORS)})")
  if not os.path.isdir(run_dir):
    raise EvaluationError(f"{run_dir}: no such run folder (make one with "
                          "python -m experiments.train)")
  episodes = file_episodes(scene_file)
  if not 0 <= index < len(episodes):
    raise EvaluationError(f"{scene_file}: no scene {index} (it holds {len(episodes)})")
  nets = networks or Networks(run_dir)
  if method not in nets.methods([method]):
    raise EvaluationError(f"{run_dir}: method {method!r} needs scorer_binary.ckpt")
  episode = episodes[index]
  cfg = nets.agent_config(max_steps=max_steps, batch=1, simulations=simulations,
                          candidates=candidates_for(simulations),
                          max_objects=len(episode.scene.objects), keep_frames=True)
  runner = lowlevel.make_executor(EXECUTOR_KIND[executor])
  try:
    (done,) = run_method(nets, method, [episode], cfg, runner, jax.random.PRNGKey(seed))
  finally:
    if hasattr(runner, "close"):
      runner.close()
  return done, list(nets.notes)


def short_evaluation(run_dir: str, seed: int = 0, scenarios: int = 1,
                     methods: str | Sequence[str] = "all") -> dict:
  """The summary of a small evaluation for ``experiments.train``'s last stage: every
  environment, ``scenarios`` each (all five in one batch per method), K = 16, teleport."""
  return evaluate_run(run_dir, scenarios=scenarios, methods=methods, simulations=16,
                      batch=5 * scenarios, seed=seed, progress=False)["summary"]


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


def plan_once(nets: Networks, scene, method: str = "tsmcts",
              simulations: int = DEFAULT_SIMULATIONS, seed: int = 0) -> PlanStep:
  """Observe ``scene`` and run one search on it (no execution)."""
  if method not in names.SEARCH_METHODS:
    raise EvaluationError(f"plan_once: {method!r} does not search")
  cfg = nets.agent_config(batch=1, simulations=simulations,
                          candidates=candidates_for(simulations),
                          max_objects=len(scene.objects))
  planner = agent.make_planner(method, nets.score_fn(method), nets.policy, cfg)
  obs, ps = agent.observe(scene, cfg)
  psi = agent.make_batch_score(planner.score_fn)(obs.rgb[None], obs.seg[None] > 0)
  action, tree = agent.make_plan_fn(planner, cfg)(agent.stack([ps]), jax.random.PRNGKey(seed))
  return PlanStep(obs, float(psi[0]), ps, tuple(int(v) for v in action[0]), tree, cfg,
                  planner.score_fn, planner.prior_fn)
