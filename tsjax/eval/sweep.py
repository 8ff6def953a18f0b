"""Batched planning sweeps over the search's c × λ (paper Eqs. 8-9): every setting on the
same scenarios, all in one vmapped search per planning step (``experiments.sweep``)."""

from __future__ import annotations

import os
from collections.abc import Sequence

import jax
import jax.numpy as jnp

from tsjax import agent, mcts, names, robot
from tsjax import config as config_lib
from tsjax.config import PlanConfig
from tsjax.eval.closed_loop import EXECUTOR_KIND, copy_episodes, progress_bar, sampled_episodes
from tsjax.eval.errors import EvaluationError
from tsjax.eval.metrics import summarize_group
from tsjax.eval.networks import Networks, check_run_dir
from tsjax.eval.options import check_plan, parse_names


def sweep_run(run_dir: str, cs: Sequence[float], lams: Sequence[float],
              ks: Sequence[int], envs: str | Sequence[str] = "all", scenarios: int = 2,
              method: str = "tsmcts", max_steps: int = names.MAX_STEPS, executor: str = "teleport",
              seed: int = 0, progress: bool = True, networks: Networks | None = None,
              plan: PlanConfig | None = None) -> dict:
  """Batched planning sweep over c × λ (paper Eqs. 8-9), one K at a time.

  For each K every (c, λ) setting runs the same scenarios, all S·E episodes as ONE batch:
  one vmapped ``tsjax.mcts.search`` call per planning step, setting s searching its E
  trees with its own (c, λ) (``agent.make_plan_fn(settings=S)``). Everything else is
  ``plan``'s (None: the ``tuned`` preset), the same for every setting; its candidates per
  node are capped at K // 2 for a small K, so that the search can compare them.

  Keys: the episodes of one K run in lockstep (``agent.run_episodes``) from the key
  ``fold_in(PRNGKey(seed), K)``; at planning step t, setting s searches with
  ``split(fold_in(fold_in(that key, 0), t), S)[s]``, split once more over its E trees
  (``tsjax.mcts.search``). ``evaluate_run`` derives its keys per method and per episode
  instead, so a setting here and the same setting there play different moves.

  Returns:
    {"settings": [{"K", "c", "lam", "episodes", "success_rate", "success_ci",
    "judge_success_rate", "tidiness", "length", "collisions"}], "grid": {"c", "lam", "K"},
    "notes", "config"}.
  """
  plan = plan or config_lib.search_tuned()
  plans = {k: config_lib.with_simulations(plan, k) for k in ks}
  env_list = parse_names(envs, names.ENVIRONMENTS, "environment")
  if method not in ("tsmcts", "tsmcts_binary", "uniform_prior"):
    raise EvaluationError(f"sweep: {method!r} does not search (use tsmcts, tsmcts_binary "
                          "or uniform_prior)")
  if scenarios < 1 or any(k < 2 for k in ks):
    raise EvaluationError("sweep: need --scenarios >= 1 and every K >= 2")
  if executor not in names.EXECUTORS:
    raise EvaluationError(f"unknown executor {executor!r} (known: {', '.join(names.EXECUTORS)})")
  for p in plans.values():
    check_plan(p)
  check_run_dir(run_dir)
  base = sampled_episodes(env_list, scenarios, seed)
  nets = networks or Networks(run_dir)
  if method not in nets.methods([method]):
    raise EvaluationError(f"{run_dir}: method {method!r} needs scorer_binary.ckpt")
  grid = [(c, lam) for c in cs for lam in lams]
  s = len(grid)
  params = mcts.SearchParams(c=jnp.asarray([g[0] for g in grid], jnp.float32),
                             lam=jnp.asarray([g[1] for g in grid], jnp.float32))
  n_obj = max(len(e.scene.objects) for e in base)
  runner = robot.make_executor(EXECUTOR_KIND[executor])
  rows = []
  try:
    for k in ks:
      cfg = nets.agent_config(plans[k], max_steps=max_steps, batch=s * len(base),
                              max_objects=n_obj, keep_frames=False)
      planner = agent.make_planner(method, nets.score_fn(method), nets.policy, cfg, params)
      compiled = agent.compile_planner(planner, cfg, nets.judge, settings=s)
      eps = [e for _ in grid for e in copy_episodes(base)]
      bar = progress_bar(max_steps + 1, progress, f"K={k}", unit="step")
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
            "seed": seed, "plan": config_lib.to_dict(plan)}
  return {"settings": rows, "grid": {"c": list(cs), "lam": list(lams), "K": list(ks)},
          "notes": list(nets.notes), "config": config}
