"""A fixed short closed-loop evaluation replays to the same actions and scores.

The fixture ``fixtures/replay.json`` was recorded with ``python -m tests.test_replay``
(tiny networks at their initial weights, fixed scenes and keys). Any change to perception,
the dynamics, the search, the planners, the low-level planner or the teleport executor that
alters behaviour changes a move or a score here; a change that only moves code does not.
"""

import json
import os
import sys

import pytest

from tsjax import config as config_lib
from tsjax import names
from tsjax.eval import closed_loop, networks

FIXTURE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "fixtures", "replay.json")
RENDERERS = ("pybullet", "mujoco")  # the teleport executor under both renderers: no arm
SEED = 3
# The library's default plan (most visited move, λ 0.3, c 1) at K = 8, C = 4.
PLAN = config_lib.PlanConfig(search=config_lib.SearchConfig(num_simulations=8, num_candidates=4))


def replay(run_dir: str) -> dict:
  """Every method on one coffee and one office scene, 3 moves, K = 8, per renderer."""
  import jax
  nets = networks.Networks(run_dir)
  episodes = closed_loop.sampled_episodes(("coffee", "office"), 1, SEED)
  from tsjax import robot
  out = {}
  for renderer in RENDERERS:
    cfg = nets.agent_config(PLAN, max_steps=3, batch=2,
                            max_objects=max(len(e.scene.objects) for e in episodes),
                            keep_frames=False, renderer=renderer)
    runner = robot.make_executor("teleport")
    key = jax.random.PRNGKey(SEED)
    records = []
    for i, method in enumerate(nets.methods(names.METHODS)):
      eps = closed_loop.run_method(nets, method, episodes, cfg, runner,
                                   jax.random.fold_in(key, i))
      records += [e.record(method, cfg.xi) for e in eps]
    out[renderer] = records
  return out


def _run(tmp):
  return replay(networks.untrained_run(os.path.join(tmp, "run"), "tiny"))


def _assert_same_records(got: list, want: list, label: str) -> None:
  """The same episodes: moves and outcomes exactly, scores and final poses to rounding."""
  assert len(got) == len(want), label
  for g, w in zip(got, want):
    where = f"{label} {w['method']} {w['scene']}"
    assert [t["action"] for t in g["trace"]] == [t["action"] for t in w["trace"]], where
    for gt, wt in zip(g["trace"], w["trace"]):
      for k in ("score", "judge", "predicted"):
        assert (gt[k] is None) == (wt[k] is None), where
        if wt[k] is not None:
          assert gt[k] == pytest.approx(wt[k], abs=2e-4), where
    for k in ("success", "judge_success", "steps", "failure", "collisions"):
      assert g[k] == w[k], (where, k)
    for go, wo in zip(g["final_objects"], w["final_objects"]):
      assert go["category"] == wo["category"], where
      for k in ("x", "y", "yaw"):
        assert go[k] == pytest.approx(wo[k], abs=1e-3), (where, k)


def test_replay_matches_the_recording(tmp_path):
  with open(FIXTURE) as f:
    want = json.load(f)
  got = json.loads(json.dumps(_run(str(tmp_path))))
  assert list(got) == list(want)
  for renderer in want:
    _assert_same_records(got[renderer], want[renderer], renderer)


TUNED_FIXTURE = os.path.join(os.path.dirname(FIXTURE), "replay_tuned.json")


def test_search_tuned_replays_the_tuned_command_line(tmp_path):
  """``--search tuned`` is the setting RESULTS.md's tuned figures were made with: the
  episodes recorded in ``fixtures/replay_tuned.json`` by the evaluation of its explicit
  flags at commit ec75b05, before ``--search`` existed (``--K 128 --root-samples 128
  --stop-xi 0.95 --clearance 1 --final-move max --lam 0 --depth-axis``; tsmcts and
  uniform_prior, one coffee and one office scene, seed 3, 3 moves, tiny networks at their
  initial weights) replay from the preset alone."""
  with open(TUNED_FIXTURE) as f:
    want = json.load(f)
  run = networks.untrained_run(str(tmp_path / "run"), "tiny")
  got = closed_loop.evaluate_run(run, envs="coffee,office", scenarios=1,
                                 methods="tsmcts,uniform_prior",
                                 plan=config_lib.search_preset("tuned"), batch=2, max_steps=3,
                                 seed=SEED, progress=False)["episodes"]
  _assert_same_records(json.loads(json.dumps(got)), want, "tuned")


if __name__ == "__main__":  # record the fixture: python -m tests.test_replay
  import tempfile
  with tempfile.TemporaryDirectory() as tmp:
    res = _run(tmp)
  with open(FIXTURE, "w") as f:
    json.dump(res, f, indent=1)
  print(f"wrote {FIXTURE}", file=sys.stderr)
