"""Batched planning sweeps over the search's K × c × λ (paper Eqs. 8-9): every setting on
the same scenarios, all in one batched search per planning step (``experiments.sweep``)."""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import agent, mcts, names, parallel, robot
from tsjax import config as config_lib
from tsjax.config import PlanConfig
from tsjax.eval.closed_loop import EXECUTOR_KIND, copy_episodes, progress_bar, sampled_episodes
from tsjax.eval.errors import EvaluationError
from tsjax.eval.metrics import summarize_group
from tsjax.eval.networks import Networks, check_run_dir
from tsjax.eval.options import check_known, check_plan, parse_names


def sweep_run(run_dir: str, cs: Sequence[float], lams: Sequence[float],
              ks: Sequence[int], envs: str | Sequence[str] = "all", scenarios: int = 2,
              method: str = "tsmcts", max_steps: int = names.MAX_STEPS, executor: str = "teleport",
              seed: int = 0, progress: bool = True, networks: Networks | None = None,
              plan: PlanConfig | None = None, mesh=None) -> dict:
  """Batched planning sweep over K × c × λ (paper Eqs. 8-9), the whole grid as one call.

  Every (K, c, λ) setting runs the same scenarios, all G·E episodes as ONE batch in
  lockstep (``agent.run_episodes``): one ``tsjax.mcts.search_trees`` call per planning
  step, sharded over ``mesh`` (None: ``tsjax.parallel.mesh()``, every device of every
  process; each process simulates every episode and the processes' episodes are compared
  at the end, ``parallel.same_everywhere``), setting s searching its E
  trees with its own c, λ, simulation budget K and candidates per node
  (``agent.make_plan_fn(settings=G)``, per-tree ``SearchParams``) inside trees
  preallocated for the largest K and C. Everything else is ``plan``'s (None: the
  ``tuned`` preset), the same for every setting; its candidates per node are capped at
  K // 2 for a small K (``config.with_simulations``), so that the search can compare them.

  Keys: each K keeps its own, ``fold_in(PRNGKey(seed), K)``, folded by the lockstep loop
  (``fold_in(fold_in(that key, 0), t)`` at planning step t); the S = |c|·|λ| settings of
  one K search with ``split(that step key, S)[s]``, split once more over their E trees.
  A tree of budget K plays as a search of that K alone (``tsjax.mcts.SearchParams``), so
  each K's episodes are those of a sweep of that K alone. ``evaluate_run`` derives its
  keys per method and per episode instead, so a setting here and the same setting there
  play different moves.

  Returns:
    {"settings": [{"K", "c", "lam", "episodes", "success_rate", "success_ci",
    "judge_success_rate", "tidiness", "length", "collisions"}], "grid": {"c", "lam", "K"},
    "notes", "config", "parallel": {"devices", "processes"}}.
  """
  plan = plan or config_lib.search_tuned()
  plans = {k: config_lib.with_simulations(plan, k) for k in ks}
  env_list = parse_names(envs, names.ENVIRONMENTS, "environment")
  if method not in ("tsmcts", "tsmcts_binary", "uniform_prior"):
    raise EvaluationError(f"sweep: {method!r} does not search (use tsmcts, tsmcts_binary "
                          "or uniform_prior)")
  if scenarios < 1 or any(k < 2 for k in ks):
    raise EvaluationError("sweep: need --scenarios >= 1 and every K >= 2")
  check_known(executor, names.EXECUTORS, "executor")
  for p in plans.values():
    check_plan(p)
  check_run_dir(run_dir)
  base = sampled_episodes(env_list, scenarios, seed)
  nets = networks or Networks(run_dir)
  if method not in nets.methods([method]):
    raise EvaluationError(f"{run_dir}: method {method!r} needs scorer_binary.ckpt")
  m = parallel.mesh() if mesh is None else mesh
  grid = [(k, c, lam) for k in ks for c in cs for lam in lams]
  budgets = [plans[k].search.num_simulations for k, _, _ in grid]
  cands = [plans[k].search.num_candidates for k, _, _ in grid]
  joint = dataclasses.replace(plan, search=dataclasses.replace(
      plan.search, num_simulations=max(budgets), num_candidates=max(cands)))
  params = mcts.SearchParams(
      c=np.asarray([g[1] for g in grid], np.float32),
      lam=np.asarray([g[2] for g in grid], np.float32),
      simulations=None if len(set(budgets)) == 1 else np.asarray(budgets, np.int32),
      candidates=None if len(set(cands)) == 1 else np.asarray(cands, np.int32))
  keys = jnp.stack([jax.random.fold_in(jax.random.PRNGKey(seed), k) for k in ks])
  n_obj = max(len(e.scene.objects) for e in base)
  cfg = nets.agent_config(joint, max_steps=max_steps, batch=len(grid) * len(base),
                          max_objects=n_obj, keep_frames=False)
  planner = agent.make_planner(method, nets.score_fn(method), nets.policy, cfg, params)
  compiled = agent.compile_planner(planner, cfg, nets.judge, settings=len(grid), mesh=m)
  runner = robot.make_executor(EXECUTOR_KIND[executor])
  eps = [e for _ in grid for e in copy_episodes(base)]
  bar = progress_bar(max_steps + 1, progress and parallel.is_main(),
                     f"sweep of {len(grid)} settings ({parallel.describe(m)})", unit="step")
  hooks = agent.Hooks(on_plan=None if bar is None else (lambda *_: bar.update(1)))
  try:
    agent.run_episodes(eps, compiled, cfg, runner, keys, hooks)
  finally:
    if bar is not None:
      bar.close()
    if hasattr(runner, "close"):
      runner.close()
  if not parallel.same_everywhere(json.dumps([e.record(method, cfg.xi) for e in eps],
                                             sort_keys=True).encode()):
    raise EvaluationError("the processes' episodes differ: their simulations diverged "
                          "(run every process with the same code, data and renderer)")
  rows = []
  for i, (k, c, lam) in enumerate(grid):
    group = [e.record(method, cfg.xi) for e in eps[i * len(base):(i + 1) * len(base)]]
    rows.append({"K": k, "c": c, "lam": lam, "episodes": len(group),
                 **summarize_group(group)})
  config = {"run": os.fspath(run_dir), "method": method, "envs": list(env_list),
            "scenarios": scenarios, "max_steps": max_steps, "executor": executor,
            "seed": seed, "plan": config_lib.to_dict(plan)}
  return {"settings": rows, "grid": {"c": list(cs), "lam": list(lams), "K": list(ks)},
          "notes": list(nets.notes), "config": config, "parallel": parallel.record(m)}
