"""Closed-loop evaluation: metrics, the results JSON of DESIGN.md, Markdown tables (paper
§VI-B, Table II), and the ``evaluate_run`` driver behind ``experiments.evaluate``.

An episode record (one dict per episode, the ``"episodes"`` list of the results JSON)::

  {"method", "env", "scene", "success", "judge_success", "final_score", "judge_score",
   "steps", "collisions", "out_of_workspace",
   "final_objects": [{"category", "x", "y", "yaw"}]}

The summary aggregates per method and environment (DESIGN.md, "Results JSON")::

  {method: {env: {"success_rate", "success_ci", "judge_success_rate", "tidiness",
                  "length", "collisions"}}}

* ``success_rate``: fraction of episodes that end tidy by the planner's own scorer
  (Ψθ ≥ ξ = 0.85) with no object off the workspace and no collision or overlap, within
  the step limit (the paper's failure rules, §VI-B).
* ``success_ci``: Wilson 95 % interval of ``success_rate``, ``[lo, hi]``.
* ``judge_success_rate``: the same rules graded by the independent judge scorer, which
  the planner never queries.
* ``tidiness``: mean final score of the planner's scorer over all episodes.
* ``length``: mean number of steps over the successful episodes (``None`` if none).
* ``collisions``: mean number of collision / overlap events per episode.

Scale: the paper runs 150 scenarios per environment. ``DEFAULT_SCENARIOS`` = 4 per
environment (100 episodes for the five methods) is what this 2-core CPU evaluates in
well under an hour at K = 32 (measured: ~1.7-2.6 s per episode step of batched TSMCTS
with the quick preset's networks at B = 16-8 on a loaded machine, plus ~1-2 min of
compilation per method).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Sequence
from typing import Any, NamedTuple

from tsjax import names
from tsjax.eval.errors import EvaluationError
from tsjax.eval.metrics import wilson_ci

# The same names as tsjax.names.METHODS / tsjax.names.ENVIRONMENTS, kept here so that
# the CLIs check their arguments without importing JAX or the simulators.

EPISODE_KEYS = ("method", "env", "scene", "success", "judge_success", "final_score",
                "judge_score", "steps", "collisions", "out_of_workspace", "final_objects")
SUMMARY_KEYS = ("success_rate", "success_ci", "judge_success_rate", "tidiness", "length",
                "collisions")
OBJECT_KEYS = ("category", "x", "y", "yaw")
EPISODE_EXTRA_KEYS = ("failure", "trace")  # optional: what ended it, the per-step scores


# ----------------------------------------------------------------------------- metrics


def candidates_for(simulations: int) -> int:
  """C, the candidates per node of a K-simulation search: 8, or K // 2 for a small K (C < K
  or the search cannot compare its candidates)."""
  return min(8, simulations // 2)


def check_search_options(ks: Sequence[int], root_samples: int, stop_xi: float | None,
                         clearance: int = 0, final_move: str = "visits") -> None:
  """``--root-samples`` (0, or more than the candidates per node of every K),
  ``--stop-xi`` (in [ξ, 1]), ``--clearance`` (>= 0) and ``--final-move`` (one of
  ``names.FINAL_MOVES``); raises EvaluationError naming the flag."""
  if root_samples and any(root_samples <= candidates_for(k) for k in ks):
    c = max(candidates_for(k) for k in ks)
    raise EvaluationError(f"--root-samples must be 0 or more than the {c} candidates per "
                          f"node, got {root_samples}")
  if stop_xi is not None and not names.XI <= stop_xi <= 1.0:
    raise EvaluationError(f"--stop-xi must lie in [{names.XI}, 1], got {stop_xi}")
  if clearance < 0:
    raise EvaluationError(f"--clearance must be >= 0, got {clearance}")
  if final_move not in names.FINAL_MOVES:
    raise EvaluationError(f"--final-move must be one of {', '.join(names.FINAL_MOVES)}, "
                          f"got {final_move!r}")


def _mean(values: Sequence[float]) -> float | None:
  return float(sum(values) / len(values)) if values else None


def summarize_group(episodes: Sequence[dict]) -> dict:
  """The six summary numbers of one (method, env) group of episode records."""
  n = len(episodes)
  wins = sum(bool(e["success"]) for e in episodes)
  lo, hi = wilson_ci(wins, n)
  return {
      "success_rate": wins / n if n else 0.0,
      "success_ci": [lo, hi],
      "judge_success_rate": (sum(bool(e["judge_success"]) for e in episodes) / n
                             if n else 0.0),
      "tidiness": _mean([float(e["final_score"]) for e in episodes]),
      "length": _mean([float(e["steps"]) for e in episodes if e["success"]]),
      "collisions": _mean([float(e["collisions"]) for e in episodes]),
  }


def summarize(episodes: Iterable[dict]) -> dict:
  """``{method: {env: summary}}`` over episode records, in first-seen order."""
  groups: dict[str, dict[str, list[dict]]] = {}
  for e in episodes:
    groups.setdefault(e["method"], {}).setdefault(e["env"], []).append(e)
  return {m: {env: summarize_group(g) for env, g in by_env.items()}
          for m, by_env in groups.items()}


def results(episodes: Sequence[dict], **extra: Any) -> dict:
  """The results JSON object: ``{"summary", "episodes"}`` (+ ``extra`` top-level keys,
  e.g. ``"config"`` or ``"notes"``)."""
  episodes = [check_episode(e) for e in episodes]
  return {"summary": summarize(episodes), "episodes": episodes, **extra}


def check_episode(e: dict) -> dict:
  """Returns ``e`` with the keys of DESIGN.md in order, then those of
  ``EPISODE_EXTRA_KEYS`` it has; raises on missing keys."""
  missing = [k for k in EPISODE_KEYS if k not in e]
  if missing:
    raise EvaluationError(f"episode record lacks {missing[0]!r}")
  out = {k: e[k] for k in EPISODE_KEYS}
  out["final_objects"] = [{k: o[k] for k in OBJECT_KEYS} for o in e["final_objects"]]
  out.update({k: e[k] for k in EPISODE_EXTRA_KEYS if k in e})
  return out


# ------------------------------------------------------------------------------ tables


def _fmt(v, spec: str) -> str:
  return "–" if v is None else format(v, spec)


def _pct(v) -> str:
  return "–" if v is None else f"{100 * v:.1f} %"


def markdown_table(summary: dict) -> str:
  """A Markdown table of a summary: one row per (method, environment), plus a per-method
  "average" row (mean of the environments' numbers) when a method has several."""
  header = ("| method | env | success | 95 % CI | judge success | tidiness | length "
            "| collisions |")
  lines = [header, "|" + "---|" * 8]
  for method, by_env in summary.items():
    rows = list(by_env.items())
    if len(rows) > 1:
      rows.append(("average", _average(list(by_env.values()))))
    for env, s in rows:
      lo, hi = s["success_ci"] if s["success_ci"] is not None else (None, None)
      ci = "–" if lo is None else f"{100 * lo:.1f}–{100 * hi:.1f} %"
      lines.append(f"| {method} | {env} | {_pct(s['success_rate'])} | {ci} "
                   f"| {_pct(s['judge_success_rate'])} | {_fmt(s['tidiness'], '.3f')} "
                   f"| {_fmt(s['length'], '.2f')} | {_fmt(s['collisions'], '.2f')} |")
  return "\n".join(lines) + "\n"


def _average(summaries: list[dict]) -> dict:
  def avg(key):
    vals = [s[key] for s in summaries if s[key] is not None]
    return _mean(vals)
  return {"success_rate": avg("success_rate"), "success_ci": None,
          "judge_success_rate": avg("judge_success_rate"), "tidiness": avg("tidiness"),
          "length": avg("length"), "collisions": avg("collisions")}


# ------------------------------------------------------------------------------ files


def write_atomic(path: str | os.PathLike, text: str | bytes) -> None:
  """Writes ``path.tmp`` then renames it onto ``path``."""
  path = os.fspath(path)
  os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
  tmp = path + ".tmp"
  mode = "wb" if isinstance(text, bytes) else "w"
  with open(tmp, mode) as f:
    f.write(text)
  os.replace(tmp, path)


def markdown_path(json_path: str | os.PathLike) -> str:
  """``FILE.json`` -> ``FILE.md`` (other names get ``.md`` appended)."""
  root, ext = os.path.splitext(os.fspath(json_path))
  return (root if ext == ".json" else os.fspath(json_path)) + ".md"


def write_results(path: str | os.PathLike, res: dict) -> str:
  """Writes the results JSON and its Markdown table beside it; returns the table."""
  table = markdown_table(res["summary"])
  write_atomic(path, json.dumps(res, indent=1, default=_json_default) + "\n")
  write_atomic(markdown_path(path), table)
  return table


def _json_default(o):
  try:
    import numpy as np
    if isinstance(o, np.generic):
      return o.item()
    if isinstance(o, np.ndarray):
      return o.tolist()
  except ImportError:  # pragma: no cover
    pass
  raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def parse_list(text: str | None, known: Sequence[str], what: str,
               all_word: str = "all") -> tuple[str, ...]:
  """``"a,b"`` -> ``("a", "b")`` checked against ``known``; ``all``/None -> ``known``."""
  if text is None or text.strip() == all_word:
    return tuple(known)
  names = tuple(t.strip() for t in text.split(",") if t.strip())
  if not names:
    raise EvaluationError(f"empty {what} list")
  for n in names:
    if n not in known:
      raise EvaluationError(f"unknown {what} {n!r} (known: {', '.join(known)})")
  return names


# ------------------------------------------------------------------------ the driver

DEFAULT_SCENARIOS = 4  # per environment on this 2-core CPU (see the module docstring)
DEFAULT_SIMULATIONS = 32
DEFAULT_BATCH = 8
_EXECUTOR_KIND = {"teleport": "teleport", "panda": "pybullet", "mujoco": "mujoco"}
CHECKPOINTS = {"scorer": "scorer.ckpt", "scorer_binary": "scorer_binary.ckpt",
               "judge": "judge.ckpt", "policy": "policy.ckpt"}
ENSEMBLE_CHECKPOINT = "{}_e{}.ckpt"  # member k >= 1 of the scorer or the judge ensemble


def ensemble_paths(run_dir: str, family: str = "scorer") -> list[str]:
  """The run's extra members of ``family`` ("scorer" or "judge": ``scorer_e1.ckpt``,
  ``scorer_e2.ckpt``, ... up to the first missing one); with ``{family}.ckpt`` they make
  the planner's Ψθ, or the judge."""
  out = []
  while os.path.exists(p := os.path.join(
      run_dir, ENSEMBLE_CHECKPOINT.format(family, len(out) + 1))):
    out.append(p)
  return out


def input_errors() -> tuple[type[Exception], ...]:
  """The exception types that mean bad input (one-line message, exit 2 in the CLIs)."""
  from tsjax import agent, config, run, scenarios  # pylint: disable=import-outside-toplevel
  from tsjax.nn import checkpoint  # pylint: disable=import-outside-toplevel
  from tsjax.world import spec  # pylint: disable=import-outside-toplevel
  errors = [EvaluationError, agent.AgentError, scenarios.ScenarioError, spec.SpecError,
            run.RunError, config.ConfigError, checkpoint.CheckpointError]
  try:
    from tsjax import iql  # pylint: disable=import-outside-toplevel
    errors.append(iql.PolicyError)
  except ImportError:
    pass
  return tuple(errors)


class Networks:
  """The networks of a run folder, loaded once: scorers as ``score_fn``s, the policy as a
  ``prior_fn``, and what is missing in ``notes``. The planner's scorer is ``scorer.ckpt``,
  or the mean of it and its ``ensemble_paths`` members when the run has them (less
  ``pessimism`` standard deviations, ``scorer.pessimistic``), and the judge is the plain
  mean of its own; the binary ablation is a single network."""

  def __init__(self, run_dir: str, pessimism: float = 0.0):
    from tsjax import scorer  # pylint: disable=import-outside-toplevel
    if not os.path.isdir(run_dir):
      raise EvaluationError(f"{run_dir}: no such run folder (make one with "
                            "python -m experiments.train)")
    path = lambda name: os.path.join(run_dir, CHECKPOINTS[name])
    if not os.path.exists(path("scorer")):
      raise EvaluationError(f"{run_dir}: no {CHECKPOINTS['scorer']}; train the run first "
                            "(python -m experiments.train)")
    self.run_dir = run_dir
    self.pessimism = pessimism
    self.notes: list[str] = []
    params, state, cfg = scorer.load(path("scorer"))
    self.size = tuple(cfg.size)
    members = [(params, state)] + [scorer.load(p)[:2] for p in ensemble_paths(run_dir)]
    self.scorer = scorer.make_ensemble_score_fn(members, pessimism)
    self.ensemble = len(members)
    if self.ensemble > 1:
      self.notes.append(f"the planner's scorer is the mean of {self.ensemble} scorers"
                        + (f" less {pessimism:g} standard deviations" if pessimism else ""))
    elif pessimism:
      self.notes.append("pessimism has no effect: the run has one scorer")
    self.binary = self.judge = None
    self.judge_members = 0
    if os.path.exists(path("scorer_binary")):
      self.binary = scorer.make_score_fn(*scorer.load(path("scorer_binary"))[:2])
    else:
      self.notes.append("no scorer_binary.ckpt: tsmcts_binary is skipped")
    if os.path.exists(path("judge")):
      judges = [path("judge")] + ensemble_paths(run_dir, "judge")
      self.judge = scorer.make_ensemble_score_fn([scorer.load(p)[:2] for p in judges])
      self.judge_members = len(judges)
      if len(judges) > 1:
        self.notes.append(f"the judge is the mean of {len(judges)} scorers")
    else:
      self.notes.append("no judge.ckpt: judge_success is false and judge_score null")
    self.policy = None
    self.grid, self.num_bins = None, None
    try:
      from tsjax import iql  # pylint: disable=import-outside-toplevel
    except ImportError:
      iql = None
    if iql is None or not os.path.exists(path("policy")):
      self.notes.append("no policy checkpoint (tsjax.iql / policy.ckpt): tsmcts, "
                        "tsmcts_binary and greedy_policy use the uniform prior")
    else:
      net, pcfg = iql.load_policy(path("policy"))
      self.policy = iql.make_prior_fn(net.params, net.bn, pcfg)
      self.grid, self.num_bins = tuple(pcfg.grid), int(pcfg.num_bins)

  def score_fn(self, method: str):
    return self.binary if method == "tsmcts_binary" else self.scorer

  def methods(self, wanted: Sequence[str]) -> tuple[str, ...]:
    return tuple(m for m in wanted if m != "tsmcts_binary" or self.binary is not None)

  def agent_config(self, **kwargs):
    from tsjax import agent  # pylint: disable=import-outside-toplevel
    from tsjax import camera  # pylint: disable=import-outside-toplevel
    return agent.AgentConfig(size=self.size, grid=self.grid or camera.DEFAULT_GRID,
                             num_bins=self.num_bins or 2, **kwargs)


def sampled_episodes(envs: Sequence[str], count: int, seed: int, scenario_config=None):
  """Fresh ``agent.Episode``s of ``count`` sampled scenarios per environment."""
  from tsjax import agent, scenarios  # pylint: disable=import-outside-toplevel
  cfg = scenario_config or scenarios.ScenarioConfig()
  return [agent.Episode(s.name, s.env, s.scene)
          for env in envs for s in scenarios.scenarios(seed, env, count, cfg)]


def file_episodes(path: str, max_objects: int | None = None):
  """Fresh ``agent.Episode``s of the scenes of a scene-spec file, settled with physics.

  Raises:
    SpecError: a bad file (the one-line message of ``tsjax.world.spec``).
  """
  from tsjax.world import physics, spec  # pylint: disable=import-outside-toplevel
  scenes = spec.load_scenes(path, max_objects=max_objects or spec.DEFAULT_MAX_OBJECTS)
  from tsjax import agent  # pylint: disable=import-outside-toplevel  (JAX: after the checks)
  base = os.path.basename(os.fspath(path))
  return [agent.Episode(f"{base}#{k}", s.environment, physics.settle(s))
          for k, s in enumerate(scenes)]


def _copy_episodes(episodes):
  from tsjax import agent  # pylint: disable=import-outside-toplevel
  return [agent.Episode(e.name, e.env, e.scene) for e in episodes]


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
  env_list = _names(envs, names.ENVIRONMENTS, "environment")
  method_list = _names(methods, names.METHODS, "method")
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
  import jax  # pylint: disable=import-outside-toplevel

  from tsjax import agent, lowlevel  # pylint: disable=import-outside-toplevel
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
  kind = _EXECUTOR_KIND[executor]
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
  from tsjax import agent, mcts  # pylint: disable=import-outside-toplevel
  planner = agent.make_planner(method, nets.score_fn(method), nets.policy, cfg,
                               mcts.SearchParams(*c_lam))
  compiled = agent.compile_planner(planner, cfg, nets.judge)
  eps = _copy_episodes(episodes)
  bar = _progress(len(eps), progress, method)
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
  import jax  # pylint: disable=import-outside-toplevel
  from tsjax import lowlevel  # pylint: disable=import-outside-toplevel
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
  runner = lowlevel.make_executor(_EXECUTOR_KIND[executor])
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


def _names(value, known, what):
  if isinstance(value, str) or value is None:
    return parse_list(value, known, what)
  value = tuple(value)
  return parse_list(",".join(value), known, what)


def _progress(total: int, enabled: bool, desc: str, unit: str = "episode"):
  """A tqdm bar over ``total`` units, or None."""
  if not enabled:
    return None
  from tqdm.auto import tqdm  # pylint: disable=import-outside-toplevel
  return tqdm(total=total, desc=desc, unit=unit, leave=False)


def untrained_run(run_dir: str, preset: str = "tiny", seed: int = 0) -> str:
  """A run folder of ``preset``'s networks at their initial weights (zero epochs of
  ``scorer.fit``, a fresh ``iql.init``): what tests, the notebook's default and timing
  runs need when no trained run is at hand. Returns ``run_dir``.
  """
  import dataclasses  # pylint: disable=import-outside-toplevel

  import jax  # pylint: disable=import-outside-toplevel
  import numpy as np  # pylint: disable=import-outside-toplevel

  from tsjax import config as config_lib  # pylint: disable=import-outside-toplevel
  from tsjax import iql, run, scorer  # pylint: disable=import-outside-toplevel
  cfg = config_lib.with_seed(config_lib.preset(preset), seed)
  os.makedirs(run_dir, exist_ok=True)
  run.write_json(os.path.join(run_dir, run.CONFIG), config_lib.to_dict(cfg))
  n = cfg.scorer.batch
  rgb = np.zeros((n,) + tuple(cfg.scorer.size) + (3,), np.uint8)
  seg = np.zeros((n,) + tuple(cfg.scorer.size), np.int16)
  psi = np.linspace(0.0, 1.0, n).astype(np.float32)
  for name, sc in (("scorer", cfg.scorer), ("scorer_binary", cfg.binary()),
                   ("judge", cfg.judge())):
    scorer.fit(dataclasses.replace(sc, epochs=0), rgb, seg, psi,
               os.path.join(run_dir, CHECKPOINTS[name]), name=name, progress=False)
  pcfg = getattr(iql, preset, iql.IQLConfig)()
  iql.save_state(os.path.join(run_dir, CHECKPOINTS["policy"]),
                 iql.init(jax.random.PRNGKey(seed), pcfg), pcfg)
  return run_dir


# ------------------------------------------------------------------- episode pictures


def _figure_png(fig) -> bytes:
  import io  # pylint: disable=import-outside-toplevel
  buf = io.BytesIO()
  fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
  return buf.getvalue()


def _figure_rgb(fig):
  import numpy as np  # pylint: disable=import-outside-toplevel
  fig.canvas.draw()
  return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def _title(kind: str, t: int, score: float, judge: float | None = None) -> str:
  s = f"{kind} s{t}  ψ={score:.2f}"
  if judge is not None and judge == judge:
    s += f"  judge={judge:.2f}"
  return s


def episode_figure(episode, xi: float = names.XI):
  """The paper's Fig. 8 for one episode: predicted states ŝ_t (top row, the planner's
  composite of the chosen move) over observed states s_t (bottom row), with scores."""
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel
  frames = episode.frames
  n = len(frames)
  fig, axes = plt.subplots(2, n, figsize=(2.4 * n, 4.4), squeeze=False)
  for t, f in enumerate(frames):
    top, bottom = axes[0, t], axes[1, t]
    prev = frames[t - 1] if t else None
    if prev is not None and prev.predicted is not None:
      top.imshow(prev.predicted)
      top.set_title(_title("pred", t, prev.predicted_score), fontsize=8)
    else:
      top.axis("off")
    if f.observed is not None:
      bottom.imshow(f.observed)
    bottom.set_title(_title("obs", t, f.observed_score, f.judge_score), fontsize=8,
                     color="green" if f.observed_score >= xi else "black")
    for ax in (top, bottom):
      ax.set_xticks([])
      ax.set_yticks([])
  outcome = "success" if episode.success else f"failure ({episode.failure or 'not tidy'})"
  fig.suptitle(f"{episode.name}: {outcome}, {episode.steps} steps", fontsize=10)
  fig.tight_layout()
  return fig


def _step_figure(image, title: str):
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel
  h, w = image.shape[:2]
  fig, ax = plt.subplots(figsize=(4.0, 4.0 * h / w + 0.4))
  ax.imshow(image)
  ax.set_title(title, fontsize=10)
  ax.set_xticks([])
  ax.set_yticks([])
  return fig


def save_episode(episode, out_dir: str, method: str, xi: float = names.XI,
                 fps: float = 1.0) -> list[str]:
  """Writes one episode's pictures and record into ``out_dir`` (each file atomically):
  ``step_TT_observed.png`` / ``step_TT_predicted.png`` (titles with the scores),
  ``episode.png`` (Fig. 8), ``episode.gif`` (observed and predicted frames in turn) and
  ``episode.json`` (the record of the results JSON plus every step). Returns the names."""
  import imageio.v2 as imageio  # pylint: disable=import-outside-toplevel
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel
  import numpy as np  # pylint: disable=import-outside-toplevel
  os.makedirs(out_dir, exist_ok=True)
  written, gif = [], []

  def put(name: str, data: bytes | str):
    write_atomic(os.path.join(out_dir, name), data)
    written.append(name)

  for t, f in enumerate(episode.frames):
    if f.observed is not None:
      fig = _step_figure(f.observed, _title("observed", t, f.observed_score, f.judge_score))
      put(f"step_{t:02d}_observed.png", _figure_png(fig))
      gif.append(_figure_rgb(fig))
      plt.close(fig)
    if f.predicted is not None:
      fig = _step_figure(f.predicted, _title("predicted", t + 1, f.predicted_score)
                         + f"  a={f.action}")
      put(f"step_{t + 1:02d}_predicted.png", _figure_png(fig))
      gif.append(_figure_rgb(fig))
      plt.close(fig)
  fig = episode_figure(episode, xi)
  put("episode.png", _figure_png(fig))
  plt.close(fig)
  if gif:
    h = max(g.shape[0] for g in gif)
    w = max(g.shape[1] for g in gif)
    gif = [np.pad(g, ((0, h - g.shape[0]), (0, w - g.shape[1]), (0, 0)), constant_values=255)
           for g in gif]
    import io  # pylint: disable=import-outside-toplevel
    buf = io.BytesIO()
    imageio.mimsave(buf, gif, format="GIF", duration=1000.0 / fps, loop=0)
    put("episode.gif", buf.getvalue())
  record = episode.record(method, xi)
  record["failure"] = episode.failure
  record["frames"] = [{"t": t, "observed_score": _num(f.observed_score),
                       "judge_score": _num(f.judge_score),
                       "action": None if f.action is None else list(f.action),
                       "predicted_score": _num(f.predicted_score)}
                      for t, f in enumerate(episode.frames)]
  put("episode.json", json.dumps(record, indent=1) + "\n")
  return written


def _num(v):
  return float(v) if v == v else None


# ------------------------------------------------------------------------------ sweeps


def parse_floats(text: str, what: str) -> tuple[float, ...]:
  """``"0.5,1,2"`` -> (0.5, 1.0, 2.0); a bad entry is an EvaluationError naming it."""
  out = []
  for t in str(text).split(","):
    t = t.strip()
    try:
      out.append(float(t))
    except ValueError:
      raise EvaluationError(f"--{what}: {t!r} is not a number") from None
  if not out:
    raise EvaluationError(f"--{what}: empty list")
  return tuple(out)


def parse_ints(text: str, what: str, minimum: int = 1) -> tuple[int, ...]:
  vals = parse_floats(text, what)
  if any(v != int(v) or v < minimum for v in vals):
    raise EvaluationError(f"--{what}: expected integers >= {minimum}, got {text!r}")
  return tuple(int(v) for v in vals)


def sweep_run(run_dir: str, cs: Sequence[float], lams: Sequence[float],
              ks: Sequence[int], envs: str | Sequence[str] = "all", scenarios: int = 2,
              method: str = "tsmcts", max_steps: int = names.MAX_STEPS, executor: str = "teleport",
              seed: int = 0, progress: bool = True, networks: Networks | None = None,
              stop_xi: float | None = None, root_samples: int = 0, clearance: int = 0,
              final_move: str = "visits", depth_axis: bool = False) -> dict:
  """Batched planning sweep over c × λ (paper Eq. 6-7), one K at a time.

  For each K every (c, λ) setting runs the same scenarios, all S·E episodes as ONE batch:
  one vmapped ``tsjax.mcts.search`` call per planning step, setting s searching its E
  trees with its own (c, λ) (``agent.make_plan_fn(settings=S)``). ``stop_xi``,
  ``root_samples``, ``clearance``, ``final_move`` and ``depth_axis`` are
  ``evaluate_run``'s, the same for every setting.

  Returns:
    {"settings": [{"K", "c", "lam", "episodes", "success_rate", "success_ci",
    "judge_success_rate", "tidiness", "length", "collisions"}], "grid": {"c", "lam", "K"},
    "notes", "config"}.
  """
  import jax  # pylint: disable=import-outside-toplevel
  import jax.numpy as jnp  # pylint: disable=import-outside-toplevel

  from tsjax import agent, lowlevel, mcts  # pylint: disable=import-outside-toplevel
  env_list = _names(envs, names.ENVIRONMENTS, "environment")
  if method not in ("tsmcts", "tsmcts_binary", "uniform_prior"):
    raise EvaluationError(f"sweep: {method!r} does not search (use tsmcts, tsmcts_binary "
                          "or uniform_prior)")
  if scenarios < 1 or any(k < 2 for k in ks):
    raise EvaluationError("sweep: need --scenarios >= 1 and every K >= 2")
  if executor not in names.EXECUTORS:
    raise EvaluationError(f"unknown executor {executor!r} (known: {', '.join(names.EXECUTORS)})")
  check_search_options(ks, root_samples, stop_xi, clearance, final_move)
  if not os.path.isdir(run_dir):
    raise EvaluationError(f"{run_dir}: no such run folder (make one with "
                          "python -m experiments.train)")
  base = sampled_episodes(env_list, scenarios, seed)
  nets = networks or Networks(run_dir)
  if method not in nets.methods([method]):
    raise EvaluationError(f"{run_dir}: method {method!r} needs scorer_binary.ckpt")
  grid = [(c, lam) for c in cs for lam in lams]
  s = len(grid)
  params = mcts.SearchParams(c=jnp.asarray([g[0] for g in grid], jnp.float32),
                             lam=jnp.asarray([g[1] for g in grid], jnp.float32))
  n_obj = max(len(e.scene.objects) for e in base)
  runner = lowlevel.make_executor(_EXECUTOR_KIND[executor])
  rows = []
  try:
    for k in ks:
      cfg = nets.agent_config(max_steps=max_steps, batch=s * len(base), simulations=k,
                              candidates=candidates_for(k), max_objects=n_obj,
                              keep_frames=False, stop_xi=stop_xi, root_samples=root_samples,
                              clearance=clearance, final_move=final_move,
                              depth_axis=depth_axis)
      planner = agent.make_planner(method, nets.score_fn(method), nets.policy, cfg, params)
      compiled = agent.compile_planner(planner, cfg, nets.judge, settings=s)
      eps = [e for _ in grid for e in _copy_episodes(base)]
      bar = _progress(max_steps + 1, progress, f"K={k}", unit="step")
      hooks = agent.Hooks(on_plan=None if bar is None else (lambda *_: bar.update(1)))
      agent.run_episodes(eps, compiled, cfg, runner,
                         jax.random.fold_in(jax.random.PRNGKey(seed), k), hooks)
      if bar is not None:
        bar.close()
      for i, (c, lam) in enumerate(grid):
        group = [e.record(method, cfg.xi) for e in eps[i * len(base):(i + 1) * len(base)]]
        rows.append({"K": k, "c": c, "lam": lam, "episodes": len(group),
                     **summarize_group(group)})
  finally:
    if hasattr(runner, "close"):
      runner.close()
  config = {"run": os.fspath(run_dir), "method": method, "envs": list(env_list),
            "scenarios": scenarios, "max_steps": max_steps, "executor": executor,
            "seed": seed, "stop_xi": stop_xi, "root_samples": root_samples,
            "clearance": clearance, "final_move": final_move, "depth_axis": depth_axis}
  return {"settings": rows, "grid": {"c": list(cs), "lam": list(lams), "K": list(ks)},
          "notes": list(nets.notes), "config": config}


def sweep_heatmap_paths(json_path: str, ks: Sequence[int]) -> dict[int, str]:
  root, ext = os.path.splitext(os.fspath(json_path))
  root = root if ext == ".json" else os.fspath(json_path)
  return {k: f"{root}_K{k}.png" for k in ks}


def plot_sweep(res: dict, json_path: str) -> list[str]:
  """Heatmaps of success rate and tidiness over c × λ, one PNG per K, beside the JSON."""
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel
  import numpy as np  # pylint: disable=import-outside-toplevel
  cs, lams, ks = res["grid"]["c"], res["grid"]["lam"], res["grid"]["K"]
  paths = sweep_heatmap_paths(json_path, ks)
  for k in ks:
    fig, axes = plt.subplots(1, 2, figsize=(4 + 1.2 * len(lams), 1.2 + 0.6 * len(cs) + 1))
    for ax, key, label in zip(axes, ("success_rate", "tidiness"), ("success rate", "tidiness")):
      m = np.full((len(cs), len(lams)), np.nan)
      for r in res["settings"]:
        if r["K"] == k:
          v = r[key]
          m[cs.index(r["c"]), lams.index(r["lam"])] = np.nan if v is None else v
      im = ax.imshow(m, vmin=0.0, vmax=1.0, cmap="viridis", aspect="auto")
      for i in range(len(cs)):
        for j in range(len(lams)):
          if m[i, j] == m[i, j]:
            ax.text(j, i, f"{m[i, j]:.2f}", ha="center", va="center",
                    color="white" if m[i, j] < 0.6 else "black", fontsize=9)
      ax.set_xticks(range(len(lams)), [f"{v:g}" for v in lams])
      ax.set_yticks(range(len(cs)), [f"{v:g}" for v in cs])
      ax.set_xlabel("λ")
      ax.set_ylabel("c")
      ax.set_title(f"{label}, K = {k}")
      fig.colorbar(im, ax=ax, fraction=0.046)
    fig.tight_layout()
    write_atomic(paths[k], _figure_png(fig))
    plt.close(fig)
  return [paths[k] for k in ks]


# --------------------------------------------------------- one planning step (notebook)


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
  import jax  # pylint: disable=import-outside-toplevel

  from tsjax import agent  # pylint: disable=import-outside-toplevel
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


def draw_actions(ax, rgb, poses, actions, probs=None, size=None, grid=None):
  """Draw moves (o, row, col, bin) on a table image: an arrow from object o's current
  cell to the target cell, labelled with the object, the bin and the probability."""
  import numpy as np  # pylint: disable=import-outside-toplevel

  from tsjax import camera  # pylint: disable=import-outside-toplevel
  size = size or rgb.shape[:2]
  grid = grid or camera.DEFAULT_GRID
  ax.imshow(rgb)
  colors = ["tab:red", "tab:orange", "tab:cyan", "tab:pink", "tab:olive", "tab:purple"]
  for i, a in enumerate(actions):
    o, row, col, rot = (int(v) for v in a)
    r0, c0 = camera.cell_center_pixel(int(poses[o][0]), int(poses[o][1]), size, grid)
    r1, c1 = camera.cell_center_pixel(row, col, size, grid)
    color = colors[i % len(colors)]
    ax.annotate("", xy=(c1 - 0.5, r1 - 0.5), xytext=(c0 - 0.5, r0 - 0.5),
                arrowprops=dict(arrowstyle="->", color=color, lw=1.5))
    label = f"o{o} r{rot}" + ("" if probs is None else f" {probs[i]:.2f}")
    ax.text(c1 - 0.5, r1 - 0.5, label, color=color, fontsize=7,
            bbox=dict(facecolor="white", alpha=0.6, lw=0, pad=1))
  ax.set_xticks([])
  ax.set_yticks([])
  return ax


def plot_tree_summary(summary: dict):
  """Bar charts of a ``agent.tree_summary``: nodes and visits per depth, and the mean
  leaf value and mean Q per depth. Returns the figure."""
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel
  import numpy as np  # pylint: disable=import-outside-toplevel
  d = np.arange(len(summary["nodes"]))
  fig, (a0, a1, a2) = plt.subplots(1, 3, figsize=(12, 3))
  a0.bar(d - 0.2, summary["nodes"], 0.4, label="nodes")
  a0.bar(d + 0.2, summary["visits"], 0.4, label="visits N(s)")
  a0.set_xlabel("depth")
  a0.legend()
  a1.plot(d, summary["mean_value"], "o-", label="mean leaf value")
  a1.plot(d, summary["mean_q"], "s--", label="mean Q(s,a)/N(s,a)")
  a1.set_xlabel("depth")
  a1.set_ylim(0, 1)
  a1.legend()
  c = np.arange(len(summary["root_visits"]))
  a2.bar(c, summary["root_visits"], color="tab:gray")
  a2.set_xlabel("root candidate")
  a2.set_ylabel("visits")
  ax2 = a2.twinx()
  ax2.plot(c, summary["root_q"], "o", color="tab:red")
  ax2.set_ylabel("mean value", color="tab:red")
  ax2.set_ylim(0, 1)
  fig.tight_layout()
  return fig
