"""The batched c × λ sweep: bad input refused, a short run end to end, and each setting's
episodes against the same setting run alone."""

import dataclasses
import json

import jax
import pytest

from tsjax import agent, mcts, robot
from tsjax import config as config_lib
from tsjax.eval import closed_loop, metrics, networks, sweep

K, SEED, MAX_STEPS, ENV, SCENES = 4, 0, 2, "office", 2
PLAN = config_lib.PlanConfig()  # the library's plan; the sweep caps its C at K // 2
PLAN_K = config_lib.PlanConfig(search=config_lib.SearchConfig(num_simulations=K,
                                                              num_candidates=K // 2))
CS, LAMS = (1.0,), (0.0, 1.0)  # two settings; λ = 0 run alone searches without rollouts
GRID = [(c, lam) for c in CS for lam in LAMS]  # the sweep's order of settings


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
  return networks.untrained_run(str(tmp_path_factory.mktemp("sweep") / "run"), "tiny")


@pytest.fixture(scope="module")
def swept(tiny_run):
  """(networks, the sweep's result, its episodes: setting s's are [s·E, (s+1)·E))."""
  nets = networks.Networks(tiny_run)
  seen, run_episodes = [], agent.run_episodes

  def spy(episodes, *args, **kwargs):
    seen.append(episodes)
    return run_episodes(episodes, *args, **kwargs)

  agent.run_episodes = spy
  try:
    res = sweep.sweep_run(tiny_run, CS, LAMS, (K,), envs=ENV, scenarios=SCENES,
                          max_steps=MAX_STEPS, seed=SEED, progress=False, networks=nets,
                          plan=PLAN)
  finally:
    agent.run_episodes = run_episodes
  (episodes,) = seen  # one K: one lockstep run of all S·E episodes
  return nets, res, episodes


def _records(episodes, xi):
  return [e.record("tsmcts", xi) for e in episodes]


def _assert_same_episode(got: dict, want: dict):
  """Moves, steps, failures, executions and final poses exactly; scores to float32
  rounding (batched network calls of other sizes)."""
  where = got["scene"]
  assert list(got) == list(want), where
  for k in got:
    if k in ("final_score", "judge_score"):
      assert got[k] == pytest.approx(want[k], abs=1e-5), (where, k)
    elif k != "trace":
      assert got[k] == want[k], (where, k)
  assert len(got["trace"]) == len(want["trace"]), where
  for g, w in zip(got["trace"], want["trace"]):
    assert list(g) == list(w), where
    assert g["action"] == w["action"] and g.get("execution") == w.get("execution"), where
    for k in ("score", "judge", "predicted"):
      assert (g[k] is None) == (w[k] is None), (where, k)
      if w[k] is not None:
        assert g[k] == pytest.approx(w[k], abs=2e-4), (where, k)


@pytest.mark.slow
def test_each_setting_plays_as_it_would_alone(tiny_run, swept):
  """Per (c, λ), the sweep's episodes are those of the same setting's closed loop alone on
  the same scenes with the same search keys: at step t, setting s of the sweep searches
  with ``split(step key, S)[s]`` (``agent.make_plan_fn`` with settings), so the planner
  alone is given that key. The sweep's row of the setting summarizes those episodes."""
  nets, res, episodes = swept
  base = closed_loop.sampled_episodes((ENV,), SCENES, SEED)
  e = len(base)
  assert len(episodes) == len(GRID) * e
  cfg = nets.agent_config(PLAN_K, max_steps=MAX_STEPS, batch=e,
                          max_objects=max(len(b.scene.objects) for b in base),
                          keep_frames=False)
  key = jax.random.fold_in(jax.random.PRNGKey(SEED), K)  # the sweep's key of this K
  runner = robot.make_executor("teleport")
  for s, (c, lam) in enumerate(GRID):
    planner = agent.make_planner("tsmcts", nets.score_fn("tsmcts"), nets.policy, cfg,
                                 mcts.SearchParams(c, lam))
    compiled = agent.compile_planner(planner, cfg, nets.judge)
    plan = compiled.plan
    compiled = compiled._replace(
        plan=lambda scenes, k, plan=plan, s=s: plan(scenes, jax.random.split(k, len(GRID))[s]))
    alone = _records(agent.run_episodes(closed_loop.copy_episodes(base), compiled, cfg,
                                        runner, key), cfg.xi)
    got = _records(episodes[s * e:(s + 1) * e], cfg.xi)
    assert [g["scene"] for g in got] == [b.name for b in base]
    for g, w in zip(got, alone):
      _assert_same_episode(g, w)
    row = res["settings"][s]
    assert (row["K"], row["c"], row["lam"], row["episodes"]) == (K, c, lam, e)
    for k, v in metrics.summarize_group(alone).items():
      assert row[k] == pytest.approx(v, abs=1e-5), (s, k)


@pytest.mark.slow
def test_sweep_and_evaluate_run_start_from_the_same_scenes(tiny_run, swept):
  """``evaluate_run`` derives its search keys per method and per episode
  (``fold_in(PRNGKey(seed), method index)``, then episode and step, ``agent.run_pool``),
  the sweep per K, step and setting (lockstep ``agent.run_episodes``): the same setting
  plays other moves there by construction. What the two share: the scenes, in order,
  and the scores of their first observation."""
  nets, _, episodes = swept
  c, lam = GRID[0]
  plan = dataclasses.replace(PLAN_K, c=c, lam=lam)
  res = closed_loop.evaluate_run(tiny_run, envs=ENV, scenarios=SCENES, methods="tsmcts",
                                 plan=plan, max_steps=MAX_STEPS, seed=SEED,
                                 progress=False, networks=nets)
  got = _records(episodes[:SCENES], res["config"]["plan"]["search"]["xi"])
  want = res["episodes"]
  assert [(g["env"], g["scene"]) for g in got] == [(w["env"], w["scene"]) for w in want]
  for g, w in zip(got, want):
    for k in ("score", "judge"):
      assert g["trace"][0][k] == pytest.approx(w["trace"][0][k], abs=2e-4), (g["scene"], k)


@pytest.mark.slow
def test_sweep_end_to_end(tmp_path, tiny_run):
  from experiments import sweep as cli
  res_path = tmp_path / "sweep.json"
  assert cli.main(["--run", tiny_run, "--c", "0.5,2", "--lam", "0,1", "--K", "4",
                   "--env", "office", "--scenarios", "1", "--max-steps", "1",
                   "--search", "paper", "--root-samples", "6", "--clearance", "1",
                   "--final-move", "max", "--depth-axis", "--out", str(res_path)]) == 0
  res = json.loads(res_path.read_text())
  plan = res["config"]["plan"]
  assert (plan["search"]["clearance"], plan["search"]["final_move"]) == (1, "max")
  assert plan["depth_axis"] is True and plan["search"]["root_samples"] == 6
  assert plan["stop_xi"] is None  # the paper preset's, not overridden
  assert "--search paper" in res["provenance"]["command"]
  assert [(r["c"], r["lam"]) for r in res["settings"]] == [(0.5, 0), (0.5, 1), (2, 0), (2, 1)]
  assert (tmp_path / "sweep_K4.png").exists()


def test_sweep_refuses_bad_input(tmp_path, capsys):
  from experiments import sweep as cli
  run = tmp_path / "run"
  run.mkdir()
  res = tmp_path / "s.json"
  assert cli.main(["--run", str(run), "--c", "0.5,x", "--out", str(res)]) == 2
  assert "--c: 'x' is not a number" in capsys.readouterr().err
  assert cli.main(["--run", str(run), "--K", "16,1", "--out", str(res)]) == 2
  assert "--K" in capsys.readouterr().err
  assert cli.main(["--run", str(run), "--method", "random", "--out", str(res)]) == 2
  assert "does not search" in capsys.readouterr().err
  assert cli.main(["--run", str(run), "--K", "16,64", "--root-samples", "8",
                   "--out", str(res)]) == 2
  assert "--root-samples" in capsys.readouterr().err
  assert cli.main(["--run", str(run), "--stop-xi", "1.5", "--out", str(res)]) == 2
  assert "--stop-xi" in capsys.readouterr().err
  assert cli.main(["--run", str(run), "--clearance", "-1", "--out", str(res)]) == 2
  assert "--clearance" in capsys.readouterr().err
  assert not res.exists()


def _sweep_episodes(tiny_run, nets, ks, **kwargs):
  """(the sweep's result, its episodes: setting i's are [i·E, (i + 1)·E))."""
  seen, run_episodes = [], agent.run_episodes

  def spy(episodes, *args, **kw):
    seen.append(episodes)
    return run_episodes(episodes, *args, **kw)

  agent.run_episodes = spy
  try:
    res = sweep.sweep_run(tiny_run, CS, LAMS, ks, envs=ENV, progress=False, networks=nets,
                          plan=PLAN, seed=SEED, **kwargs)
  finally:
    agent.run_episodes = run_episodes
  (episodes,) = seen  # the whole grid: one lockstep run
  return res, episodes


def _assert_each_k_as_alone(tiny_run, ks, compare, **small):
  """The sweep over ``ks`` as one call gives, for each K of ``compare``, the episodes and
  rows of the sweep of that K alone."""
  nets = networks.Networks(tiny_run)
  res, episodes = _sweep_episodes(tiny_run, nets, ks, **small)
  assert [(r["K"], r["c"], r["lam"]) for r in res["settings"]] == [
      (k, c, lam) for k in ks for c, lam in GRID]
  assert res["parallel"] == {"devices": 1, "processes": 1}
  xi = res["config"]["plan"]["search"]["xi"]
  s = len(GRID)
  e = len(episodes) // (len(ks) * s)
  for k in compare:
    i = ks.index(k)
    alone, alone_eps = _sweep_episodes(tiny_run, nets, (k,), **small)
    got = _records(episodes[i * s * e:(i + 1) * s * e], xi)
    want = _records(alone_eps, xi)
    assert len(got) == len(want) == s * e
    for g, w in zip(got, want):
      _assert_same_episode(g, w)
    for g, w in zip(res["settings"][i * s:(i + 1) * s], alone["settings"]):
      assert list(g) == list(w)
      for key in g:
        assert g[key] == pytest.approx(w[key], abs=1e-5), (k, key)


def test_a_sweep_over_k_in_one_call_plays_each_k_as_alone(tiny_run):
  """``--K 4,8`` as one call: K 4's trees (budget 4, 2 candidates per node inside trees of
  K 8, C 4; the library's plan caps C at K // 2) play as the sweep of K 4 alone."""
  _assert_each_k_as_alone(tiny_run, (4, 8), (4,), scenarios=1, max_steps=1)


@pytest.mark.slow
def test_a_sweep_over_k_16_and_64_plays_each_as_alone(tiny_run):
  """``--K 16,64`` as one call gives, per K, the episodes of ``--K 16`` and ``--K 64``."""
  _assert_each_k_as_alone(tiny_run, (16, 64), (16, 64), scenarios=SCENES, max_steps=MAX_STEPS)


@pytest.mark.slow
def test_sweep_over_two_processes_writes_what_one_process_does(tiny_run, tmp_path):
  """``--K 4,8`` on 2 processes (gloo, 127.0.0.1; 4 settings × 1 scene: 4 trees over 2
  devices): process 0 writes the rows of the one-process sweep, process 1 nothing."""
  from experiments import sweep as cli
  from tests.test_parallel import free_port, run_python
  args = ["--run", tiny_run, "--c", "1", "--lam", "0,1", "--K", "4,8", "--env", ENV,
          "--scenarios", "1", "--max-steps", "1", "--search", "paper"]
  assert cli.main(args + ["--out", str(tmp_path / "one.json")]) == 0
  code = "import sys; from experiments import sweep; sys.exit(sweep.main(sys.argv[1:]))"
  port = free_port()
  procs = [run_python(code, 1, args + ["--out", str(tmp_path / f"p{i}.json"),
                                       "--coordinator", f"127.0.0.1:{port}",
                                       "--num-processes", "2", "--process-id", i],
                      timeout=900, wait=False) for i in (0, 1)]
  for p in procs:
    _, err = p.communicate(timeout=900)
    assert p.returncode == 0, err[-3000:]
  one = json.loads((tmp_path / "one.json").read_text())
  two = json.loads((tmp_path / "p0.json").read_text())
  assert two["parallel"] == {"devices": 2, "processes": 2} and one["parallel"]["processes"] == 1
  assert len(two["settings"]) == len(one["settings"]) == 4
  for g, w in zip(two["settings"], one["settings"]):
    assert list(g) == list(w)
    for k in g:
      assert g[k] == pytest.approx(w[k], abs=1e-5), k
  assert not (tmp_path / "p1.json").exists() and not list(tmp_path.glob("p1_*.png"))
