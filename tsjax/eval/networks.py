"""A run folder's networks: the checkpoints ``experiments.train`` writes, loaded once as the
closed loop's scorers and prior, and a run at initial weights for tests and timing."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence

import jax
import numpy as np

from tsjax import agent, camera, policy, run, scorer
from tsjax import config as config_lib
from tsjax.agent.weighted import Weighted
from tsjax.config import PlanConfig
from tsjax.eval.errors import EvaluationError

CHECKPOINTS = {"scorer": "scorer.ckpt", "scorer_binary": "scorer_binary.ckpt",
               "judge": "judge.ckpt", "policy": "policy.ckpt"}
ENSEMBLE_CHECKPOINT = "{}_e{}.ckpt"  # member k >= 1 of the scorer or the judge ensemble


def check_run_dir(run_dir: str) -> None:
  """Raise EvaluationError unless ``run_dir`` is a folder."""
  if not os.path.isdir(run_dir):
    raise EvaluationError(f"{run_dir}: no such run folder (make one with "
                          "python -m experiments.train)")


def ensemble_paths(run_dir: str, family: str = "scorer") -> list[str]:
  """The run's extra members of ``family`` ("scorer" or "judge": ``scorer_e1.ckpt``,
  ``scorer_e2.ckpt``, ... up to the first missing one); with ``{family}.ckpt`` they make
  the planner's Ψθ, or the judge."""
  out = []
  while os.path.exists(p := os.path.join(
      run_dir, ENSEMBLE_CHECKPOINT.format(family, len(out) + 1))):
    out.append(p)
  return out


def weighted_scorer(members, pessimism: float = 0.0, dtype: str = "float32") -> Weighted:
  """``scorer.make_ensemble_score_fn(members, pessimism, dtype)`` as a ``Weighted`` of the
  members' [(params, state)]: the same Ψθ, its weights an argument of jitted planning."""
  scorer.make_ensemble_score_fn(members, pessimism, dtype)  # its checks, now
  return Weighted(lambda w, rgb, mask: scorer.make_ensemble_score_fn(w, pessimism, dtype)(
      rgb, mask), [tuple(m) for m in members])


def weighted_prior(params: dict, bn: dict, config) -> Weighted:
  """``policy.make_prior_fn(params, bn, config)`` as a ``Weighted`` of (params, bn)."""
  return Weighted(lambda w, scenes, poses: policy.make_prior_fn(w[0], w[1], config)(
      scenes, poses), (params, bn))


class Networks:
  """The networks of a run folder, loaded once: scorers as ``score_fn``s, the policy as a
  ``prior_fn`` (``tsjax.agent.weighted.Weighted``: called like closures, their weights
  passed to jitted planning as arguments), and what is missing in ``notes``. The planner's scorer is ``scorer.ckpt``,
  or the mean of it and its ``ensemble_paths`` members when the run has them (less
  ``pessimism`` standard deviations, ``scorer.pessimistic``), and the judge is the plain
  mean of its own; the binary ablation is a single network."""

  def __init__(self, run_dir: str, pessimism: float = 0.0):
    check_run_dir(run_dir)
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
    self.scorer = weighted_scorer(members, pessimism, cfg.dtype)
    self.ensemble = len(members)
    if self.ensemble > 1:
      self.notes.append(f"the planner's scorer is the mean of {self.ensemble} scorers"
                        + (f" less {pessimism:g} standard deviations" if pessimism else ""))
    elif pessimism:
      self.notes.append("pessimism has no effect: the run has one scorer")
    self.binary = self.judge = None
    self.judge_members = 0
    if os.path.exists(path("scorer_binary")):
      b_params, b_state, b_cfg = scorer.load(path("scorer_binary"))
      self.binary = weighted_scorer([(b_params, b_state)], dtype=b_cfg.dtype)
    else:
      self.notes.append("no scorer_binary.ckpt: tsmcts_binary is skipped")
    if os.path.exists(path("judge")):
      judges = [path("judge")] + ensemble_paths(run_dir, "judge")
      loaded = [scorer.load(p) for p in judges]
      self.judge = weighted_scorer([m[:2] for m in loaded], dtype=loaded[0][2].dtype)
      self.judge_members = len(judges)
      if len(judges) > 1:
        self.notes.append(f"the judge is the mean of {len(judges)} scorers")
    else:
      self.notes.append("no judge.ckpt: judge_success is false and judge_score null")
    self.policy = None
    self.grid, self.num_bins = None, None
    if not os.path.exists(path("policy")):
      self.notes.append("no policy.ckpt: tsmcts, tsmcts_binary and greedy_policy use the "
                        "uniform prior")
    else:
      net, pcfg = policy.load_policy(path("policy"))
      self.policy = weighted_prior(net.params, net.bn, pcfg)
      self.grid, self.num_bins = tuple(pcfg.grid), int(pcfg.num_bins)

  def score_fn(self, method: str):
    """The planner's scorer of ``method``: the binary ablation's, or the run's Ψθ."""
    return self.binary if method == "tsmcts_binary" else self.scorer

  def methods(self, wanted: Sequence[str]) -> tuple[str, ...]:
    """``wanted`` less the methods whose networks the run lacks (tsmcts_binary)."""
    return tuple(m for m in wanted if m != "tsmcts_binary" or self.binary is not None)

  def agent_config(self, plan: PlanConfig = PlanConfig(), **kwargs) -> agent.AgentConfig:
    """An ``agent.AgentConfig`` planning by ``plan`` at the networks' image size, grid and
    rotation bins."""
    search = dataclasses.replace(plan.search, grid=self.grid or camera.DEFAULT_GRID)
    return agent.AgentConfig(plan=dataclasses.replace(plan, search=search), size=self.size,
                             num_bins=self.num_bins or 2, **kwargs)


def untrained_run(run_dir: str, preset: str = "tiny", seed: int = 0) -> str:
  """A run folder of ``preset``'s networks at their initial weights (zero epochs of
  ``scorer.fit``, a fresh ``policy.init``): what tests, the notebook's default and timing
  runs need when no trained run is at hand. Returns ``run_dir``.
  """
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
  pcfg = config_lib.policy_preset(preset)
  policy.save_state(os.path.join(run_dir, CHECKPOINTS["policy"]),
                    policy.init(jax.random.PRNGKey(seed), pcfg), pcfg)
  return run_dir
