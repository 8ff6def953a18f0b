"""Making a TTU-style dataset folder (``tsjax.data.generation``): byte-determinism (seeds,
workers, parts, resume), merging parts, and experiments.generate's CLI and preview."""

import json
import os
import shutil

import numpy as np
import pytest

from experiments import dataset_stats
from experiments import generate as generate_cli
from tiny_dataset import digest, generate
from tsjax import cores
from tsjax.data import generation, schema, store, ttu


def test_same_seed_same_bytes_other_seed_other_bytes(tmp_path, data_dir):
  generate(tmp_path / "again")
  assert digest(tmp_path / "again") == digest(data_dir)
  generate(tmp_path / "other", seed=4, trajectories=2)
  assert (digest(tmp_path / "other")["shard_00000.npz"]
          != digest(data_dir)["shard_00000.npz"])


def test_two_workers_write_the_same_bytes(tmp_path, data_dir):
  generate(tmp_path / "w2", workers=2)
  assert digest(tmp_path / "w2") == digest(data_dir)


def test_resume_after_a_lost_shard_and_a_leftover_tmp(tmp_path, data_dir):
  d = tmp_path / "resume"
  shutil.copytree(data_dir, d)
  os.remove(d / "shard_00002.npz")
  (d / "shard_00001.npz.tmp").write_bytes(b"half a shard")  # as a kill -9 leaves it
  with open(d / "manifest.json") as f:  # as left before the first run ended
    m = json.load(f)
  m["complete"] = False
  m.pop("counts")
  (d / "manifest.json").write_text(json.dumps(m))
  with pytest.raises(schema.DatasetError, match="other settings"):
    generate(d, seed=9)
  generate(d)
  assert digest(d) == digest(data_dir)


def test_resume_refuses_a_foreign_shard(tmp_path, data_dir):
  d = tmp_path / "foreign"
  shutil.copytree(data_dir, d)
  np.savez(d / "shard_00001.npz", x=np.zeros(3))
  with pytest.raises(schema.DatasetError, match="shard_00001.npz"):
    generate(d)


def test_generate_cli_errors_leave_nothing(tmp_path, capsys):
  out = tmp_path / "cli"
  for argv in (["--size", "95x128"], ["--trajectories", "0"], ["--shard-size", "0"],
               ["--seed", "-1"], ["--workers", "0"]):
    assert generate_cli.main(["--out", str(out), "--no-progress"] + argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error" in err
    assert not out.exists()
  with pytest.raises(SystemExit) as e:
    generate_cli.main(["--out", str(out), "--env", "kitchen"])
  assert e.value.code == 2 and capsys.readouterr().err.count("\n") == 1


def test_generate_cli_with_preview_and_stats(tmp_path, capsys):
  out = tmp_path / "cli"
  assert generate_cli.main(["--out", str(out), "--env", "bathroom", "--trajectories", "2",
                            "--shard-size", "2", "--no-progress", "--preview"]) == 0
  assert "wrote 2 trajectories (10 frames" in capsys.readouterr().out
  import imageio.v2 as imageio
  png = imageio.imread(out / "preview.png")
  assert png.ndim == 3 and png.shape[1] > png.shape[0]
  stats = dataset_stats.compute(str(out))
  assert list(stats["environments"]) == ["bathroom"]
  row = stats["total"]
  assert row["trajectories"] == 2 and row["frames"] == 10
  assert 1 <= row["templates"] <= 2 and row["templates_available"] >= 20
  assert row["categories"] >= 1 and row["instances"] >= row["categories"]
  assert dataset_stats.main([str(out), "--json"]) == 0
  assert json.loads(capsys.readouterr().out)["total"]["frames"] == 10
  assert dataset_stats.main([str(tmp_path / "none")]) == 1
  assert capsys.readouterr().err.count("\n") == 1


@pytest.mark.slow
def test_benchmark_reports_its_keys():
  from experiments.benchmarks import dataset as bench
  out = bench.run(quick=True)
  assert set(out) == {"dataset.frames_per_s", "dataset.frames_per_s_2workers",
                      "dataset.stream_frames_per_s"}
  assert all(v > 0 for v in out.values())


# ------------------------------------------------------------------ workers and parts

def test_workers_default_to_the_cores_this_process_may_use(monkeypatch):
  monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 3, 5}, raising=False)
  assert cores.local_cores() == 3 and generation.check_workers(None) == 3
  assert generation.check_workers(2) == 2
  for bad in (0, -1, 1.5, True):
    with pytest.raises(schema.DatasetError, match="workers"):
      generation.check_workers(bad)


def test_part_shards_are_disjoint_and_cover_every_shard():
  for num_shards in (1, 3, 7, 10):
    cfg = ttu.GenerateConfig(trajectories=num_shards * 2, shard_size=2)
    for n in (1, 2, 3, 4, 12):
      got = [k for i in range(1, n + 1) for k in generation.part_shards(cfg, (i, n))]
      assert got == list(range(num_shards)), (num_shards, n)
  cfg = ttu.GenerateConfig(trajectories=6, shard_size=2)  # 3 shards in 2 parts: 1 and 2
  assert list(generation.part_shards(cfg, (1, 2))) == [0]
  assert list(generation.part_shards(cfg, (2, 2))) == [1, 2]
  for bad in ((0, 2), (3, 2), (1, 0), (1,), "1/2", (1.0, 2)):
    with pytest.raises(schema.DatasetError, match="part"):
      generation.check_part(bad)


def test_two_parts_in_one_folder_equal_one_process(tmp_path, data_dir):
  d = tmp_path / "parts"
  m1 = generate(d, part=(1, 2))
  assert m1["part"] == [1, 2] and m1["shards"] == ["shard_00000.npz"] and m1["complete"]
  assert sorted(os.listdir(d)) == ["manifest.part-1-of-2.json", "shard_00000.npz"]
  with pytest.raises(schema.DatasetError, match="no manifest.json"):
    store.read_manifest(d)  # not a dataset until every part is done
  m2 = generate(d, part=(2, 2))  # the last part merges
  assert m2 == store.read_manifest(data_dir)
  assert digest(d) == digest(data_dir)  # manifest.json and shards, byte for byte


def test_parts_copied_together_merge_to_one_process(tmp_path, data_dir):
  a, b, both = tmp_path / "host_a", tmp_path / "host_b", tmp_path / "both"
  generate(a, part=(1, 3))
  generate(b, part=(3, 3))
  with pytest.raises(schema.DatasetError, match=r"shard_00001.npz is missing; run part 2/3"):
    generation.merge(str(a))
  generate(b, part=(2, 3))
  for src in (a, b):
    shutil.copytree(src, both, dirs_exist_ok=True)
  (both / "manifest.json.0123456789abcdef0123456789abcdef.tmp").write_text("{")  # a kill
  assert generate_cli.main(["--merge", str(both)]) == 0
  assert digest(both) == digest(data_dir)
  assert generate_cli.main(["--merge", str(both)]) == 0  # merged: nothing to do
  assert digest(both) == digest(data_dir)


def test_an_interrupted_part_resumes(tmp_path, data_dir):
  d = tmp_path / "resume_part"
  generate(d, part=(2, 2))
  os.remove(d / "shard_00002.npz")
  (d / "shard_00002.npz.tmp").write_bytes(b"half a shard")  # part 2's, as a kill -9 leaves it
  (d / "shard_00000.npz.tmp").write_bytes(b"part 1 still writing")  # another part's
  m = generate(d, part=(2, 2))  # keeps shard 1, makes shard 2
  assert m["part"] == [2, 2] and m["shards"] == ["shard_00001.npz", "shard_00002.npz"]
  assert sorted(os.listdir(d)) == ["manifest.part-2-of-2.json", "shard_00000.npz.tmp",
                                   "shard_00001.npz", "shard_00002.npz"]
  os.remove(d / "shard_00000.npz.tmp")
  assert "part" not in generate(d, part=(1, 2))  # the last part merges
  assert digest(d) == digest(data_dir)


def test_a_part_of_other_settings_is_refused_by_name(tmp_path, capsys):
  d = tmp_path / "mixed"
  generate(d, part=(1, 2))
  for kw, name in ((dict(seed=4), "seed 3 != 4"), (dict(size=(120, 160)), "image_size"),
                   (dict(trajectories=8), "trajectories 6 != 8"),
                   (dict(renderer="mujoco"), "renderer 'pybullet' != 'mujoco'")):
    with pytest.raises(schema.DatasetError, match=f"part 1/2 .*other settings.*{name}"):
      generate(d, part=(2, 2), **kw)
  with pytest.raises(schema.DatasetError, match="parts of 2 .*not of 3"):
    generate(d, part=(2, 3))
  assert generate_cli.main(["--out", str(d), "--trajectories", "6", "--shard-size", "2",
                            "--seed", "4", "--part", "2/2", "--no-progress"]) == 2
  err = capsys.readouterr().err
  assert err.count("\n") == 1 and "seed 3 != 4" in err
  assert sorted(os.listdir(d)) == ["manifest.part-1-of-2.json", "shard_00000.npz"]


def test_parts_that_disagree_are_not_merged(tmp_path):
  a, b = tmp_path / "seed3", tmp_path / "seed4"
  generate(a, part=(1, 2))
  generate(b, part=(2, 2), seed=4)
  shutil.copytree(b, a, dirs_exist_ok=True)  # parts started at once with other seeds
  with pytest.raises(schema.DatasetError, match="other settings .*seed"):
    generation.merge(str(a))
  assert not (a / "manifest.json").exists()


def test_one_process_finishes_a_folder_of_parts(tmp_path, data_dir):
  d = tmp_path / "finish"
  generate(d, part=(1, 2))
  generate(d)  # part 2 never ran: one process makes its shards
  assert digest(d) == digest(data_dir)


def test_generate_cli_part_errors_are_one_line_exit_2(tmp_path, capsys):
  out = tmp_path / "cli_part"
  for argv in (["--out", str(out), "--part", "3/2"], ["--out", str(out), "--part", "x"],
               ["--out", str(out), "--part", "0/2"], ["--merge", str(out), "--part", "1/2"],
               ["--out", str(out), "--merge", str(out)], []):
    with pytest.raises(SystemExit) as e:
      generate_cli.main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.count("\n") == 1, (argv, err)
  assert "1 <= I <= N" in generate_cli_error(["--out", str(out), "--part", "3/2"], capsys)
  assert not out.exists()
  assert generate_cli.main(["--merge", str(out)]) == 2
  assert capsys.readouterr().err.count("\n") == 1


def generate_cli_error(argv, capsys):
  with pytest.raises(SystemExit):
    generate_cli.main(argv)
  return capsys.readouterr().err
