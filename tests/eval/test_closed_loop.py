"""The closed-loop evaluation and one scene tidied: bad input refused before any episode
(one line, exit 2, nothing written), and short end-to-end runs on an untrained tiny run."""

import dataclasses
import json
import os
import subprocess
import sys

import pytest

from tsjax import config as config_lib
from tsjax.eval import closed_loop, metrics, networks
from tsjax.eval.errors import EvaluationError

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_cli_bad_scene_file(tmp_path, capsys):
  from experiments import evaluate as cli
  run = tmp_path / "run"
  run.mkdir()
  bad = tmp_path / "bad.json"
  bad.write_text(json.dumps({"environment": "dining", "objects": [
      {"category": "plate", "x": 0.0, "y": 0.0, "yaw": 0.0},
      {"category": "frok", "x": 0.1, "y": 0.2, "yaw": 0.0}]}))
  out = tmp_path / "out.json"
  code = cli.main(["--run", str(run), "--scenes", str(bad), "--out", str(out)])
  err = capsys.readouterr().err
  assert code == 2
  assert err.count("\n") == 1 and "frok" in err and "Traceback" not in err
  assert not out.exists() and not (tmp_path / "out.md").exists()
  code = cli.main(["--run", str(tmp_path / "nope"), "--out", str(out)])
  assert code == 2 and "no such run folder" in capsys.readouterr().err
  code = cli.main(["--run", str(run), "--methods", "tsmcts,best", "--out", str(out)])
  assert code == 2 and "unknown method 'best'" in capsys.readouterr().err
  assert not out.exists()


def test_cli_bad_input_exit_status(tmp_path):
  bad = tmp_path / "bad.json"
  bad.write_text("{not json")
  out = tmp_path / "o.json"
  proc = subprocess.run(
      [sys.executable, "-m", "experiments.evaluate", "--run", str(tmp_path), "--scenes",
       str(bad), "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=120)
  assert proc.returncode == 2
  lines = [l for l in proc.stderr.splitlines() if not l.startswith("pybullet build time")]
  assert len(lines) == 1 and "not valid JSON" in lines[0], proc.stderr
  assert not out.exists()


def test_bad_stop_threshold_and_fallback_are_refused_before_running(tmp_path):
  def plan(**search):
    return config_lib.PlanConfig(search=config_lib.SearchConfig(**search))
  for kwargs, needle in (({"fallback": "drop"}, "fallback"),
                         ({"plan": plan(root_samples=8, num_candidates=8)}, "--root-samples"),
                         ({"pessimism": -1.0}, "--pessimism"),
                         ({"plan": plan(leaves_per_step=3)}, "--W"),
                         ({"plan": plan(num_simulations=8, num_candidates=8)}, "--C"),
                         ({"plan": plan(final_move="best")}, "--final-move"),
                         ({"plan": plan(clearance=-1)}, "--clearance")):
    with pytest.raises(EvaluationError, match=needle):
      closed_loop.evaluate_run(str(tmp_path / "missing"), methods="random", **kwargs)


@pytest.mark.parametrize("flags, needle", [
    (["--stop-xi", "0.5"], "--stop-xi: expected in"), (["--c", "-1"], "--c: expected >= 0"),
    (["--lam", "1.5"], "--lam: expected in"), (["--K", "8"], "--C must be in"),
    (["--search", "paper", "--W", "3"], "--W must be"),
])
def test_bad_search_flags_are_one_line_naming_the_flag(tmp_path, capsys, flags, needle):
  from experiments import evaluate as cli
  out = tmp_path / "o.json"
  assert cli.main(["--run", str(tmp_path), "--out", str(out)] + flags) == 2
  err = capsys.readouterr().err
  assert err.count("\n") == 1 and needle in err, err
  assert not out.exists()


def test_tidy_refuses_bad_input(tmp_path, capsys):
  from experiments import tidy
  run = tmp_path / "run"
  run.mkdir()
  bad = tmp_path / "bad.json"
  bad.write_text(json.dumps({"environment": "office", "objects": [
      {"category": "book", "x": 0.9, "y": 0.0, "yaw": 0}]}))  # off the table
  out = tmp_path / "tidy"
  assert tidy.main(["--run", str(run), "--scene", str(bad), "--out", str(out)]) == 2
  err = capsys.readouterr().err
  assert err.count("\n") == 1 and "object 0" in err and not out.exists()


@pytest.mark.slow
def test_evaluate_end_to_end_on_an_untrained_tiny_run(tmp_path):
  from experiments import evaluate as cli
  run = networks.untrained_run(str(tmp_path / "run"), "tiny")
  out = tmp_path / "res.json"
  assert cli.main(["--run", run, "--env", "coffee,mixed", "--scenarios", "1", "--K", "4",
                   "--C", "2", "--root-samples", "16", "--max-steps", "2",
                   "--methods", "tsmcts,random", "--out", str(out)]) == 0
  res = json.loads(out.read_text())
  assert set(res["summary"]) == {"tsmcts", "random"}
  assert set(res["summary"]["tsmcts"]) == {"coffee", "mixed"}
  assert len(res["episodes"]) == 4
  for e in res["episodes"]:
    assert list(e) == list(metrics.EPISODE_KEYS + metrics.EPISODE_EXTRA_KEYS)
    assert 0 <= e["steps"] <= 2 and len(e["trace"]) == e["steps"] + 1
  assert (tmp_path / "res.md").exists()
  # A method's episodes depend on the seed, not on which other methods run beside it.
  assert res["config"]["plan"] == config_lib.to_dict(dataclasses.replace(
      config_lib.search_tuned(), search=dataclasses.replace(
          config_lib.search_tuned().search, num_simulations=4, num_candidates=2,
          root_samples=16)))  # the tuned preset, three fields overridden
  assert res["provenance"]["command"].startswith("python -m experiments.evaluate --run")
  alone = closed_loop.evaluate_run(run, envs="coffee,mixed", scenarios=1, max_steps=2,
                                   methods="random", plan=config_lib.search_preset("tuned"))
  assert alone["episodes"] == [e for e in res["episodes"] if e["method"] == "random"]


@pytest.mark.slow
def test_tidy_end_to_end(tmp_path):
  from experiments import tidy
  run = networks.untrained_run(str(tmp_path / "run"), "tiny")
  scene = tmp_path / "scene.json"
  scene.write_text(json.dumps({"environment": "office", "objects": [
      {"category": "book", "x": 0.1, "y": 0.1, "yaw": 20},
      {"category": "mug", "x": -0.1, "y": -0.2, "yaw": 0}]}))
  out = tmp_path / "tidy"
  assert tidy.main(["--run", run, "--scene", str(scene), "--out", str(out), "--K", "4",
                    "--C", "2", "--max-steps", "2"]) == 0
  names = set(os.listdir(out))
  assert {"episode.json", "episode.gif", "episode.png", "step_00_observed.png"} <= names
  rec = json.loads((out / "episode.json").read_text())
  assert len(rec["frames"]) >= 1 and rec["scene"] == "scene.json#0"


@pytest.mark.parametrize("content, needle", [
    (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff", "not UTF-8 text"),
    (json.dumps({"environment": "dining", "objects": []}).encode(), "no objects"),
])
def test_scene_files_a_new_user_tries_are_one_line(tmp_path, capsys, content, needle):
  """A photograph passed as a scene spec, and a table with nothing on it: one line naming
  the file, exit 2, nothing written (not a traceback from the reader or the search)."""
  from experiments import evaluate, tidy
  run = tmp_path / "run"
  run.mkdir()
  scene = tmp_path / "scene.json"
  scene.write_bytes(content)
  out = tmp_path / "out"
  for main, args in ((evaluate.main, ["--scenes", str(scene), "--out", str(out) + ".json"]),
                     (tidy.main, ["--scene", str(scene), "--out", str(out)])):
    code = main(["--run", str(run)] + args)
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and f"{scene}: " in err and needle in err, err
  assert sorted(os.listdir(tmp_path)) == ["run", "scene.json"]


def test_the_observer_is_checked_and_defaults_to_the_learned_renderer(tmp_path):
  with pytest.raises(EvaluationError, match="unknown observer 'blender'"):
    closed_loop.evaluate_run(str(tmp_path), methods="random", observer="blender")
  assert closed_loop.learned_renderer(str(tmp_path)) == "pybullet"  # no config.json
  (tmp_path / "config.json").write_text(json.dumps({"data": {"renderer": "mujoco"}}))
  assert closed_loop.learned_renderer(str(tmp_path)) == "mujoco"


@pytest.mark.slow
def test_evaluate_observed_through_mujoco_records_both_renderers(tmp_path):
  from experiments import evaluate as cli
  run = networks.untrained_run(str(tmp_path / "run"), "tiny")
  out = tmp_path / "res.json"
  assert cli.main(["--run", run, "--env", "coffee", "--scenarios", "1", "--max-steps", "1",
                   "--methods", "random", "--observer", "mujoco", "--out", str(out)]) == 0
  res = json.loads(out.read_text())
  assert res["config"]["observer"] == "mujoco" and res["config"]["judge_renderer"] == "pybullet"
  assert "--observer mujoco" in res["provenance"]["command"]


def test_distributed_flags_that_do_not_fit_are_one_line(tmp_path, capsys):
  """--num-processes / --process-id that do not fit, or a partial set: one line on stderr,
  exit 2, nothing written (evaluate and sweep alike)."""
  from experiments import evaluate, sweep
  out = tmp_path / "o.json"
  for cli in (evaluate, sweep):
    for extra, needle in ((["--coordinator", "127.0.0.1:1", "--num-processes", "2",
                            "--process-id", "2"], "--process-id 2 is not in 0..1"),
                          (["--num-processes", "2"], "go together")):
      assert cli.main(["--run", str(tmp_path), "--out", str(out)] + extra) == 2
      err = capsys.readouterr().err
      assert err.count("\n") == 1 and needle in err, err
  assert not out.exists() and not (tmp_path / "o.md").exists()


SMALL_EVALUATION = ["--env", "coffee", "--scenarios", "3", "--methods", "tsmcts",
                    "--K", "4", "--C", "2", "--root-samples", "0", "--max-steps", "2",
                    "--batch", "3"]


def _evaluate_proc(run, out, devices=1, extra=()):
  from tests.test_parallel import run_python
  code = "import sys; from experiments import evaluate; sys.exit(evaluate.main(sys.argv[1:]))"
  return run_python(code, devices, ["--run", run, "--out", out] + SMALL_EVALUATION
                    + list(extra), timeout=900, wait=False)


def _assert_same_episodes(got: list, want: list):
  """Scenes, moves, steps and judged success exactly; scores to float32 rounding."""
  assert [(g["scene"], g["method"]) for g in got] == [(w["scene"], w["method"]) for w in want]
  for g, w in zip(got, want):
    assert [t["action"] for t in g["trace"]] == [t["action"] for t in w["trace"]], g["scene"]
    for k in ("steps", "success", "judge_success", "failure"):
      assert g[k] == w[k], (g["scene"], k)
    for k in ("final_score", "judge_score"):
      assert g[k] == pytest.approx(w[k], abs=2e-4), (g["scene"], k)


def _evaluate_apart(run, tmp_path, procs: dict) -> dict:
  """One device in this process, then the subprocesses ``procs`` (name -> Popen); returns
  the one-device results after checking that every subprocess exited 0."""
  from experiments import evaluate
  one = tmp_path / "one.json"
  assert evaluate.main(["--run", run, "--out", str(one)] + SMALL_EVALUATION) == 0
  for name, proc in procs.items():
    _, err = proc.communicate(timeout=900)
    assert proc.returncode == 0, (name, err[-3000:])
  want = json.loads(one.read_text())
  assert want["parallel"] == {"devices": 1, "processes": 1}
  assert any(e["steps"] > 0 for e in want["episodes"])
  return want


def _assert_same_run(got: dict, want: dict, mesh: dict):
  assert got["parallel"] == mesh and got["config"] == want["config"]
  _assert_same_episodes(got["episodes"], want["episodes"])


def test_evaluate_split_over_two_processes_equals_one_process(trained_tiny_run, tmp_path):
  """The trained tiny run's tsmcts on 3 scenes split over 2 processes (gloo, 127.0.0.1;
  process 0 runs scenes 0 and 2, process 1 scene 1, each on its own device, the records
  gathered): the episodes of one process on one device; only process 0 writes, and its
  results record both processes."""
  from tests.test_parallel import free_port
  port = free_port()
  procs = {f"p{i}": _evaluate_proc(trained_tiny_run, str(tmp_path / f"p{i}.json"),
                                   extra=["--coordinator", f"127.0.0.1:{port}",
                                          "--num-processes", "2", "--process-id", i])
           for i in (0, 1)}
  want = _evaluate_apart(trained_tiny_run, tmp_path, procs)
  _assert_same_run(json.loads((tmp_path / "p0.json").read_text()), want,
                   {"devices": 2, "processes": 2})
  assert not (tmp_path / "p1.json").exists() and not (tmp_path / "p1.md").exists()


@pytest.mark.slow  # the default suite checks sharded plans in tests/agent/test_planners.py
def test_evaluate_on_four_devices_equals_one_device(trained_tiny_run, tmp_path):
  """The same 3 scenes with every planning call's trees sharded over 4 forced devices
  (batch 3 padded to 4 trees): the episodes of one device."""
  procs = {"four": _evaluate_proc(trained_tiny_run, str(tmp_path / "four.json"), devices=4)}
  want = _evaluate_apart(trained_tiny_run, tmp_path, procs)
  _assert_same_run(json.loads((tmp_path / "four.json").read_text()), want,
                   {"devices": 4, "processes": 1})
