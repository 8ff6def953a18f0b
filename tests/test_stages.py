import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from experiments import train
from tsjax import stages
from tsjax import config as config_lib
from tsjax import run as run_lib
from tsjax import scorer

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SINGLE = ("scorer", "scorer_binary", "judge")
SCORER_STAGES = [s for s in stages.STAGES if s.name in ("data",) + SINGLE]  # no policy here


def _no_image_loads(monkeypatch):
  """Make loading every trajectory's images an error: the stages stream their frames."""
  def refuse(*_, **__):
    raise AssertionError("a stage loaded the whole dataset's images")
  monkeypatch.setattr(stages.store, "load", refuse)
  monkeypatch.setattr(stages.store, "frames", refuse)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
  """The tiny preset's data + three scorers, run once through the stage driver, none of
  its stages loading the dataset's images whole."""
  base = tmp_path_factory.mktemp("train")
  data_dir, run_dir = str(base / "data"), str(base / "run")
  cfg = config_lib.tiny()
  metrics = run_lib.open_run(run_dir, config_lib.to_dict(cfg))
  metrics.update(preset=cfg.preset, config=config_lib.to_dict(cfg))
  ctx = stages.Context(cfg, data_dir, run_dir, make_data=True, progress=False)
  with pytest.MonkeyPatch.context() as mp:
    _no_image_loads(mp)
    metrics = stages.run_stages(ctx, metrics, SCORER_STAGES)
  return data_dir, run_dir, metrics


def _one_line_error(capsys, *needles):
  err = capsys.readouterr().err.strip()
  assert len(err.splitlines()) == 1, err
  for needle in needles:
    assert needle in err, err
  return err


def test_part_masks_are_disjoint_and_cover_the_training_split():
  """Every judge_every-th training trajectory of each environment goes to the judge, so
  both parts hold every environment (the dataset deals environments out by index % 4: a
  split by index parity alone gave the judge dining and bathroom only)."""
  index = np.arange(16)
  env = index % 4
  split = np.isin(index, [5, 10]).astype(int)  # two val trajectories
  main = stages.part_mask(split, index, "main", 2, env)
  judge = stages.part_mask(split, index, "judge", 2, env)
  np.testing.assert_array_equal(np.flatnonzero(judge), [4, 6, 7, 9, 12, 15])
  np.testing.assert_array_equal(np.flatnonzero(main), [0, 1, 2, 3, 8, 11, 13, 14])
  np.testing.assert_array_equal(stages.part_mask(split, index, "val", 2, env), split == 1)
  assert set(env[main]) == set(env[judge]) == {0, 1, 2, 3}
  third = stages.part_mask(split, index, "judge", 3, env)
  np.testing.assert_array_equal(np.flatnonzero(third), [8, 11, 13, 14])
  # The order of the rows does not matter, only the indices.
  perm = np.random.default_rng(0).permutation(16)
  np.testing.assert_array_equal(stages.part_mask(split[perm], index[perm], "judge", 2, env[perm]),
                                judge[perm])


def test_tiny_run_writes_metrics_checkpoints_and_plots(tiny_run):
  data_dir, run_dir, metrics = tiny_run
  assert metrics["finished"] and metrics["stages_done"] == ["data", "scorer", "scorer_binary",
                                                            "judge"]
  on_disk = run_lib.load_metrics(run_dir)
  assert on_disk["preset"] == "tiny" and on_disk["config"] == config_lib.to_dict(
      config_lib.tiny())
  for name in SINGLE:
    res = on_disk[name]
    for key in ("val_mse", "precision@0.85", "recall@0.85", "spearman_t", "mean_score_by_t"):
      assert key in res, (name, key)
    assert len(res["mean_score_by_t"]) == 5 and 0.0 <= res["val_mse"] <= 1.0
    by_env = res["recall@0.85_by_group"]  # tidy val frames passed, per environment
    assert set(by_env) <= {"coffee", "dining", "office", "bathroom"} and by_env
    assert all(v is None or 0.0 <= v <= 1.0 for v in by_env.values())
    assert os.path.exists(os.path.join(run_dir, f"{name}.ckpt"))
    assert name in on_disk["seconds"]
  assert on_disk["seconds"]["total"] >= sum(on_disk["seconds"][n] for n in SINGLE)
  parts = on_disk["data"]["trajectories_by_part"]
  assert parts["main"] > 0 and parts["judge"] > 0 and parts["val"] > 0
  by_env = on_disk["data"]["trajectories_by_part_and_env"]
  assert sum(v["judge"] for v in by_env.values()) == parts["judge"]
  # The judge saw other trajectories than the main scorer, the binary scorer the same ones.
  assert on_disk["judge"]["train_frames"] == 5 * parts["judge"]
  assert on_disk["scorer_binary"]["train_frames"] == on_disk["scorer"]["train_frames"]
  with open(os.path.join(run_dir, "config.json")) as f:
    assert json.load(f) == config_lib.to_dict(config_lib.tiny())
  for png in ("scorer_pr.png", "scorer_by_t.png"):
    assert os.path.getsize(os.path.join(run_dir, png)) > 1000
  _, _, cfg = scorer.load(os.path.join(run_dir, "scorer_binary.ckpt"))
  assert cfg.binary and cfg == config_lib.tiny().binary()
  assert not [f for f in os.listdir(run_dir) if f.endswith(".tmp")]
  # The run made its dataset, so the frame sidecar is the dataset's, one part per shard.
  parts = sorted(os.listdir(os.path.join(data_dir, "frames")))
  shards = run_lib.read_json(os.path.join(data_dir, "manifest.json"))["shards"]
  assert parts == [s.replace(".npz", ".rgb-seg.frames") for s in shards]
  assert not os.path.exists(os.path.join(run_dir, "frames"))


def test_ensemble_members_train_on_the_main_part_with_their_own_seeds(tiny_run, tmp_path,
                                                                     monkeypatch):
  """ensemble = 2: a second main scorer (seed + 2) and a second judge (seed + 3, on the
  judge part), the val metrics of each mean, and a planner's Ψθ that is the mean of the
  two main networks. The run's own frame sidecar is in RUN/frames (the dataset is not
  the run's)."""
  import dataclasses

  import jax.numpy as jnp

  from tsjax.eval import networks

  data_dir, base_run, base = tiny_run
  cfg = dataclasses.replace(config_lib.tiny(), ensemble=2)
  run_dir = str(tmp_path / "run")
  metrics = run_lib.open_run(run_dir, config_lib.to_dict(cfg))
  for name in ("scorer.ckpt", "judge.ckpt"):
    shutil.copy(os.path.join(base_run, name), run_dir)
  metrics["stages_done"] = ["scorer", "judge"]
  metrics["scorer"], metrics["judge"] = base["scorer"], base["judge"]
  ctx = stages.Context(cfg, data_dir, run_dir, make_data=False, progress=False)
  wanted = ("data", "scorer", "scorer_e1", "scorer_e2", "scorer_ensemble", "judge",
            "judge_e1", "judge_ensemble")
  _no_image_loads(monkeypatch)
  metrics = stages.run_stages(ctx, metrics, [s for s in stages.STAGES if s.name in wanted])
  assert os.path.isdir(os.path.join(run_dir, "frames"))
  assert metrics["stages_done"] == ["scorer", "judge", "data", "scorer_e1", "scorer_ensemble",
                                    "judge_e1", "judge_ensemble"]
  assert metrics["scorer_e1"]["train_frames"] == base["scorer"]["train_frames"]
  assert metrics["scorer_e1"]["trained_with"] == ["scorer", "scorer_e1"]
  assert metrics["judge_e1"]["train_frames"] == base["judge"]["train_frames"]
  seeds = {n: scorer.load(os.path.join(run_dir, f"{n}.ckpt"))[2].seed
           for n in ("scorer", "scorer_e1", "judge", "judge_e1")}
  s0 = cfg.scorer.seed
  assert seeds == {"scorer": s0, "scorer_e1": s0 + 2, "judge": s0 + 1, "judge_e1": s0 + 3}
  assert metrics["scorer_ensemble"]["members"] == ["scorer", "scorer_e1"]
  assert metrics["judge_ensemble"]["members"] == ["judge", "judge_e1"]
  assert 0.0 <= metrics["scorer_ensemble"]["val_mse"] <= 1.0
  nets = networks.Networks(run_dir)
  assert nets.ensemble == 2 and nets.judge_members == 2
  assert any("planner's scorer is the mean of 2" in n for n in nets.notes)
  rgb = jnp.asarray(np.random.default_rng(0).uniform(size=(2, *cfg.scorer.size, 3)), jnp.float32)
  mask = rgb[..., 0] > 0.3
  one = [scorer.make_score_fn(*scorer.load(os.path.join(run_dir, n))[:2])(rgb, mask)
         for n in ("scorer.ckpt", "scorer_e1.ckpt")]
  np.testing.assert_allclose(nets.scorer(rgb, mask), (one[0] + one[1]) / 2, rtol=1e-5)
  assert not np.allclose(one[0], one[1])  # two different networks


def test_rerun_skips_finished_stages(tiny_run):
  data_dir, run_dir, metrics = tiny_run
  before = run_lib.load_metrics(run_dir)
  ctx = stages.Context(config_lib.tiny(), data_dir, run_dir, make_data=True, progress=False)
  after = stages.run_stages(ctx, dict(before), SCORER_STAGES)
  for name in SINGLE:
    assert after[name] == before[name] and after["seconds"][name] == before["seconds"][name]


def test_cli_refuses_a_finished_run_and_another_config(tiny_run, capsys):
  data_dir, run_dir, _ = tiny_run
  args = ["--preset", "tiny", "--data", data_dir, "--out", run_dir, "--no-progress"]
  assert train.main(args) == 1
  _one_line_error(capsys, "finished run", "--resume")
  assert train.main(args + ["--seed", "5"]) == 1
  _one_line_error(capsys, "another config", "scorer.seed")


def test_cli_refuses_bad_data_folders(tiny_run, tmp_path, capsys):
  data_dir, _, _ = tiny_run
  out = str(tmp_path / "run")
  missing = str(tmp_path / "nope")
  assert train.main(["--preset", "tiny", "--data", missing, "--out", out]) == 1
  _one_line_error(capsys, "nope")
  os.makedirs(tmp_path / "empty")
  assert train.main(["--preset", "tiny", "--data", str(tmp_path / "empty"), "--out", out]) == 1
  _one_line_error(capsys, "manifest.json")
  with open(os.path.join(data_dir, "manifest.json")) as f:
    manifest = json.load(f)
  for name, change, needle in (("old", {"schema_version": 0}, "schema version"),
                               ("big", {"image_size": [96, 128]}, "images are 96x128")):
    fake = tmp_path / name
    os.makedirs(fake)
    with open(fake / "manifest.json", "w") as f:
      json.dump({**manifest, **change}, f)
    assert train.main(["--preset", "tiny", "--data", str(fake), "--out", out]) == 1
    _one_line_error(capsys, needle)
  assert not os.path.exists(out)  # nothing written for bad input


def test_cli_exit_status_and_message_in_a_subprocess(tmp_path):
  proc = subprocess.run([sys.executable, "-m", "experiments.train", "--preset", "tiny",
                         "--data", str(tmp_path / "missing"), "--out", str(tmp_path / "r")],
                        cwd=ROOT, capture_output=True, text=True, timeout=120)
  assert proc.returncode == 1
  lines = proc.stderr.strip().splitlines()
  assert len(lines) == 1 and "missing" in lines[0] and "Traceback" not in proc.stderr


def test_open_run_refuses_a_folder_that_is_not_a_run(tmp_path):
  (tmp_path / "stuff.txt").write_text("x")
  with pytest.raises(run_lib.RunError, match="not a run folder"):
    run_lib.open_run(str(tmp_path), {"a": 1})


def test_write_json_is_atomic_and_valid(tmp_path):
  path = str(tmp_path / "m.json")
  run_lib.write_json(path, {"x": float("nan"), "y": np.float32(0.5), "z": [1, float("inf")]})
  assert run_lib.read_json(path) == {"x": None, "y": 0.5, "z": [1, None]}
  assert os.listdir(tmp_path) == ["m.json"]


@pytest.mark.slow
def test_cli_tiny_end_to_end_with_every_stage(tmp_path):
  """The whole CLI (every stage, the policy's included) on the tiny preset."""
  shutil.rmtree(tmp_path, ignore_errors=True)
  os.makedirs(tmp_path)
  proc = subprocess.run([sys.executable, "-m", "experiments.train", "--preset", "tiny",
                         "--out", str(tmp_path / "run"), "--no-progress"],
                        cwd=tmp_path, capture_output=True, text=True, timeout=900,
                        env={**os.environ, "PYTHONPATH": ROOT})
  assert proc.returncode == 0, proc.stderr[-2000:]
  metrics = run_lib.load_metrics(str(tmp_path / "run"))
  assert metrics["finished"] and "judge" in metrics
  assert "scorer" in proc.stdout and "judge" in proc.stdout


def test_the_planner_and_the_judge_can_have_ensembles_of_different_sizes():
  import dataclasses
  cfg = dataclasses.replace(config_lib.tiny(), ensemble=3, judge_ensemble=1)
  assert (cfg.members("scorer"), cfg.members("judge")) == (3, 1)
  ctx = stages.Context(cfg, "unused", "unused", make_data=False, progress=False)
  names = {s.name for s in stages.STAGES if s.available(ctx)}
  assert {"scorer_e1", "scorer_e2", "scorer_ensemble"} <= names
  assert not names & {"scorer_e3", "judge_e1", "judge_ensemble"}
  both = dataclasses.replace(cfg, judge_ensemble=None)  # None: as many as the planner's
  assert both.members("judge") == 3
  assert config_lib.from_dict(config_lib.to_dict(cfg)) == cfg
  with pytest.raises(config_lib.ConfigError, match="judge_ensemble"):
    dataclasses.replace(cfg, judge_ensemble=5)


def test_a_run_made_before_a_config_key_existed_still_resumes(tmp_path):
  """A key added to TrainConfig since a run was made (here judge_ensemble) is filled in
  with its default before the stored config is compared; another value is refused."""
  import dataclasses
  cfg = config_lib.tiny()
  normalize = lambda d: config_lib.to_dict(config_lib.from_dict(d))
  run_dir = str(tmp_path / "run")
  run_lib.open_run(run_dir, config_lib.to_dict(cfg))
  stored = run_lib.read_json(os.path.join(run_dir, run_lib.CONFIG))
  del stored["judge_ensemble"]  # as an older version wrote it
  run_lib.write_json(os.path.join(run_dir, run_lib.CONFIG), stored)
  with pytest.raises(run_lib.RunError, match="judge_ensemble"):
    run_lib.open_run(run_dir, config_lib.to_dict(cfg))  # compared as stored: refused
  assert run_lib.open_run(run_dir, config_lib.to_dict(cfg), normalize=normalize) == {}
  other = dataclasses.replace(cfg, judge_ensemble=1)
  with pytest.raises(run_lib.RunError, match="judge_ensemble"):
    run_lib.open_run(run_dir, config_lib.to_dict(other), normalize=normalize)
  stored["ensemble"] = 99  # a stored config the config class refuses
  run_lib.write_json(os.path.join(run_dir, run_lib.CONFIG), stored)
  with pytest.raises(run_lib.RunError, match="another config"):
    run_lib.open_run(run_dir, config_lib.to_dict(cfg), normalize=normalize)
