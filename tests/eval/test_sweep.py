"""The batched c × λ sweep: bad input refused, and a short run end to end."""

import json

import pytest

from tsjax.eval import networks


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
  return networks.untrained_run(str(tmp_path_factory.mktemp("sweep") / "run"), "tiny")


@pytest.mark.slow
def test_sweep_end_to_end(tmp_path, tiny_run):
  from experiments import sweep as cli
  res_path = tmp_path / "sweep.json"
  assert cli.main(["--run", tiny_run, "--c", "0.5,2", "--lam", "0,1", "--K", "4",
                   "--env", "office", "--scenarios", "1", "--max-steps", "1",
                   "--root-samples", "6", "--clearance", "1", "--final-move", "max",
                   "--depth-axis", "--out", str(res_path)]) == 0
  res = json.loads(res_path.read_text())
  assert (res["config"]["clearance"], res["config"]["final_move"]) == (1, "max")
  assert res["config"]["depth_axis"] is True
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
