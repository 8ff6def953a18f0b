"""Closed-loop evaluation (paper §VI-B, Table II): the scenarios, every method's episodes on
them, the ``evaluate_run`` driver behind ``experiments.evaluate``, and one scene tidied with
its frames (``experiments.tidy``). Planning without executing (one search to look at, moves
planned on an image) is ``tsjax.eval.open_loop``.

The episode records are summarized by ``tsjax.eval.metrics`` and written by
``tsjax.eval.report``.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Sequence

import jax
from tqdm.auto import tqdm

from tsjax import agent, names, parallel, robot
from tsjax import config as config_lib
from tsjax import run as run_lib
from tsjax import scenarios as scenarios_lib
from tsjax.eval.errors import EvaluationError
from tsjax.eval.metrics import results
from tsjax.eval.networks import Networks, check_run_dir
from tsjax.config import PlanConfig
from tsjax.eval.options import (DEFAULT_BATCH, DEFAULT_SCENARIOS, check_known, check_plan,
                                parse_names)
from tsjax.nn import checkpoint
from tsjax.render import BACKENDS
from tsjax.world import physics, spec

# names.EXECUTORS -> the kind of ``robot.make_executor``
EXECUTOR_KIND = {"teleport": "teleport", "panda": "pybullet", "mujoco": "mujoco"}


def input_errors() -> tuple[type[Exception], ...]:
  """The exception types that mean bad input (one-line message, exit 2 in the CLIs)."""
  errors = [EvaluationError, agent.AgentError, scenarios_lib.ScenarioError, spec.SpecError,
            run_lib.RunError, config_lib.ConfigError, checkpoint.CheckpointError]
  errors.append(config_lib.PolicyError)
  return tuple(errors)


def learned_renderer(run_dir: str) -> str:
  """The renderer of the dataset a run's networks learned from (its ``config.json``'s
  ``data.renderer``; "pybullet" when the run does not say)."""
  path = os.path.join(run_dir, run_lib.CONFIG)
  if not os.path.exists(path):
    return "pybullet"
  data = run_lib.read_json(path).get("data") or {}
  renderer = data.get("renderer", "pybullet")
  if renderer not in BACKENDS:
    raise EvaluationError(f"{path}: unknown data.renderer {renderer!r}")
  return renderer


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
                 scenarios: int = DEFAULT_SCENARIOS, scenes_file: str | None = None,
                 methods: str | Sequence[str] = "all", plan: PlanConfig | None = None,
                 batch: int = DEFAULT_BATCH, max_steps: int = names.MAX_STEPS,
                 executor: str = "teleport", seed: int = 0, progress: bool = True,
                 keep_frames: bool = False, networks: Networks | None = None,
                 fallback: str | None = None, pessimism: float = 0.0,
                 place_check: bool = True, grasp_retry: bool = True,
                 observer: str | None = None, mesh=None) -> dict:
  """Closed-loop evaluation of a run (paper §VI-B, Table II): every method on the same
  scenarios.

  Args:
    run_dir: a run folder of ``experiments.train`` (scorer.ckpt, scorer_binary.ckpt,
      judge.ckpt, policy.ckpt).
    envs: "all", a comma-separated string or a sequence of environment names.
    scenarios: sampled scenarios per environment (ignored with ``scenes_file``).
    scenes_file: a scene-spec JSON file whose scenes replace the sampled ones.
    methods: "all", a comma-separated string or a sequence of method names.
    plan: how every search method plans (``tsjax.config.PlanConfig``; None: the ``tuned``
      preset, ``config.search_tuned()``).
    batch: rows of the batched search (``agent.run_pool``); max_steps: moves per episode.
    executor: "teleport", "panda" (PyBullet Franka Panda) or "mujoco".
    seed: scenario sampling and search keys.
    progress: tqdm bars.
    keep_frames: keep per-step images in memory (not written to the JSON).
    networks: preloaded ``Networks`` of ``run_dir``.
    fallback: with an arm, "teleport" moves the objects it finds no grasp for
      (``robot.make_executor``); None reports them as missed grasps.
    pessimism: κ of the planner's ensemble score, mean - κ·std (``Networks``; 0: the mean).
    place_check: the arms' grasps are chosen so that the hand clears the other objects at
      the place (``AgentConfig``; no effect on the teleport executor).
    grasp_retry: a grasp that missed an object is not planned for it again
      (``AgentConfig``; no effect on the teleport executor).
    observer: the renderer every state is observed through, "pybullet" or "mujoco" (None:
      the one the run's networks learned from, ``learned_renderer``). The judge grades
      through the learned one whatever the observer, so it measures the table, not the
      renderer.
    mesh: the devices each planning call's trees are sharded over. None: with one
      process, every device (``parallel.mesh()``); with several (``jax.distributed``),
      each process runs its share of the episodes (``parallel.process_share``: every
      P-th, each with the key of its index) on its own devices (``parallel.local_mesh()``)
      and the records are gathered on every process (``gather_records``), so that every
      process returns what one process would.

  Returns:
    The results JSON object: {"summary", "episodes", "notes", "config"}, the config with
    the resolved ``plan``, ``observer`` and ``judge_renderer``.

  Raises:
    The types of ``input_errors()`` on bad input, before any episode runs.
  """
  plan = plan or config_lib.search_tuned()
  env_list = parse_names(envs, names.ENVIRONMENTS, "environment")
  method_list = parse_names(methods, names.METHODS, "method")
  if scenarios < 1:
    raise EvaluationError(f"--scenarios must be >= 1, got {scenarios}")
  if batch < 1 or max_steps < 1:
    raise EvaluationError("need batch >= 1 and max steps >= 1")
  check_known(executor, names.EXECUTORS, "executor")
  if not pessimism >= 0:
    raise EvaluationError(f"--pessimism must be >= 0, got {pessimism}")
  check_plan(plan)
  if fallback not in (None, "teleport"):
    raise EvaluationError(f"unknown fallback {fallback!r} (known: teleport)")
  if observer is not None:
    check_known(observer, BACKENDS, "observer")
  check_run_dir(run_dir)
  learned = learned_renderer(run_dir)
  observer = observer or learned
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
  cfg = nets.agent_config(plan, max_steps=max_steps, batch=min(batch, len(episodes)),
                          max_objects=n_obj, keep_frames=keep_frames,
                          place_check=place_check, grasp_retry=grasp_retry,
                          renderer=observer, judge_renderer=learned)
  # With several processes each runs its share of the episodes on its own devices.
  split = jax.process_count() > 1 and mesh is None
  mine = parallel.process_share(len(episodes)) if split else list(range(len(episodes)))
  if mesh is not None:
    m = mesh
  else:
    m = parallel.local_mesh() if split else parallel.mesh()
  run_cfg = dataclasses.replace(cfg, batch=max(1, min(cfg.batch, len(mine))))
  kind = EXECUTOR_KIND[executor]
  runner = robot.make_executor(kind, fallback=None if kind == "teleport" else fallback)
  key = jax.random.PRNGKey(seed)
  share: dict[str, list] = {}
  try:
    for method in method_list:
      # Each method's key is fixed by its name, not by the other methods in the command.
      eps = run_method(nets, method, [episodes[i] for i in mine], run_cfg, runner,
                       jax.random.fold_in(key, names.METHODS.index(method)),
                       progress and parallel.is_main(), m, ids=mine) if mine else []
      share[method] = [e.record(method, cfg.xi) for e in eps]
  finally:
    if hasattr(runner, "close"):
      runner.close()
  records = gather_records(mine, share, method_list, len(episodes)) if split else \
      [r for method in method_list for r in share[method]]
  config = {"run": os.fspath(run_dir), "envs": list(env_list), "methods": list(method_list),
            "scenarios": None if scenes_file else scenarios, "scenes_file": scenes_file,
            "plan": config_lib.to_dict(cfg.plan), "batch": cfg.batch,
            "max_steps": max_steps, "executor": executor, "fallback": fallback,
            "pessimism": pessimism, "place_check": place_check, "grasp_retry": grasp_retry,
            "seed": seed, "stop": cfg.stop, "stop_on_no_gain": cfg.stop_on_no_gain,
            "size": list(cfg.size), "num_bins": cfg.num_bins, "observer": cfg.renderer,
            "judge_renderer": cfg.judge_renderer}
  return results(records, notes=list(nets.notes), config=config,
                 parallel=parallel.record(m))


def gather_records(mine: Sequence[int], share: dict, methods: Sequence[str], n: int) -> list:
  """Every process's episode records (``share``: method -> the records of its episodes
  ``mine``) merged on every process, method by method in episode order: the records of
  one process that ran all ``n`` episodes."""
  sent = json.dumps({"ids": list(mine), "records": share}).encode()
  by_method: dict[str, list] = {m: [None] * n for m in methods}
  for part in parallel.gather_bytes(sent):
    got = json.loads(part)
    for method in methods:
      for i, rec in zip(got["ids"], got["records"][method]):
        by_method[method][i] = rec
  missing = [i for m in methods for i, r in enumerate(by_method[m]) if r is None]
  if missing:
    raise EvaluationError(f"no process ran episodes {missing[:5]} (run every process with "
                          "the same flags)")
  return [r for m in methods for r in by_method[m]]


def run_method(nets: Networks, method: str, episodes, cfg, runner, key,
               progress: bool = False, mesh=None, ids=None):
  """Fresh copies of ``episodes`` run to their end with one method on ``cfg.batch`` rows
  (``agent.run_pool``: episode i's course depends on its scene and ``key`` folded with
  ``ids[i]`` (default i) alone), its
  searches planned by ``cfg.plan`` (λ = 0: no rollouts, ``agent.make_plan_fn``) and
  sharded over ``mesh`` (None: ``tsjax.parallel.mesh()``); returns them."""
  m = parallel.mesh() if mesh is None else mesh
  planner = agent.make_planner(method, nets.score_fn(method), nets.policy, cfg)
  compiled = agent.compile_planner(planner, cfg, nets.judge, mesh=m)
  eps = copy_episodes(episodes)
  bar = progress_bar(len(eps), progress, f"{method} ({parallel.describe(m)})")
  hooks = agent.Hooks(on_done=None if bar is None else (lambda _: bar.update(1)))
  agent.run_pool(eps, compiled, cfg, runner, key, hooks, ids=ids)
  if bar is not None:
    bar.close()
  return eps


def tidy_scene(run_dir: str, scene_file: str, method: str = "tsmcts",
               plan: PlanConfig | None = None, max_steps: int = names.MAX_STEPS,
               executor: str = "teleport", seed: int = 0, index: int = 0,
               networks: Networks | None = None):
  """One episode on scene ``index`` of a scene-spec file, with every frame kept
  (``experiments.tidy``), planned by ``plan`` (None: the ``tuned`` preset). Returns
  (episode, notes).

  Raises:
    The types of ``input_errors()`` on bad input.
  """
  plan = plan or config_lib.search_tuned()
  check_known(method, names.METHODS, "method")
  check_known(executor, names.EXECUTORS, "executor")
  check_plan(plan)
  check_run_dir(run_dir)
  episodes = file_episodes(scene_file)
  if not 0 <= index < len(episodes):
    raise EvaluationError(f"{scene_file}: no scene {index} (it holds {len(episodes)})")
  nets = networks or Networks(run_dir)
  if method not in nets.methods([method]):
    raise EvaluationError(f"{run_dir}: method {method!r} needs scorer_binary.ckpt")
  episode = episodes[index]
  cfg = nets.agent_config(plan, max_steps=max_steps, batch=1,
                          max_objects=len(episode.scene.objects), keep_frames=True)
  runner = robot.make_executor(EXECUTOR_KIND[executor])
  try:
    (done,) = run_method(nets, method, [episode], cfg, runner, jax.random.PRNGKey(seed))
  finally:
    if hasattr(runner, "close"):
      runner.close()
  return done, list(nets.notes)


def short_evaluation(run_dir: str, seed: int = 0, scenarios: int = 1,
                     methods: str | Sequence[str] = "all",
                     plan: PlanConfig | None = None) -> dict:
  """The summary of a small evaluation for ``experiments.train``'s last stage: every
  environment, ``scenarios`` each (all five in one batch per method), teleport, planned
  by ``plan`` (None: the ``tuned`` preset)."""
  return evaluate_run(run_dir, scenarios=scenarios, methods=methods, plan=plan,
                      batch=5 * scenarios, seed=seed, progress=False)["summary"]
