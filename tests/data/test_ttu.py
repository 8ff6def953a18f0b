"""Making the TTU-style dataset: layout and labels, byte-determinism (seeds, workers, parts,
resume), the npz writer, the CLIs and the preview."""

import json
import os
import shutil
import zipfile

import numpy as np
import pytest

from experiments import dataset_stats
from experiments import generate as generate_cli
from tiny_dataset import N_TRAJ, digest, generate
from tsjax import camera, ellipse, names
from tsjax.data import schema, store, ttu
from tsjax.world import objects


def test_manifest_and_shards(data_dir):
  m = store.read_manifest(data_dir)
  assert m["schema_version"] == schema.SCHEMA_VERSION and m["complete"]
  assert m["image_size"] == [96, 128] and m["T"] == 5 and m["grid"] == [12, 16]
  assert m["max_objects"] == ttu.MAX_OBJECTS and m["renderer"] == "pybullet"
  assert m["categories"] == list(objects.CATEGORY_NAMES)
  assert len(m["catalog"]) == len(m["categories"])
  assert len(m["templates"]) >= 100
  assert set(m["splits"]) == {"train", "val"} and m["splits"]["val"]
  assert m["shards"] == ["shard_00000.npz", "shard_00001.npz", "shard_00002.npz"]
  assert sorted(os.listdir(data_dir)) == ["manifest.json"] + m["shards"]
  assert sum(sum(c.values()) for c in m["counts"].values()) == N_TRAJ


def test_arrays_shapes_dtypes_and_labels(traj, data_dir):
  m = store.read_manifest(data_dir)
  n, t, big_n = N_TRAJ, 5, ttu.MAX_OBJECTS
  for name, (dtype, _) in schema.ARRAYS.items():
    assert getattr(traj, name).dtype == np.dtype(dtype), name
  assert traj.rgb.shape == (n, t, 96, 128, 3) and traj.seg.shape == (n, t, 96, 128)
  assert traj.poses.shape == (n, t, big_n, 7) and traj.actions.shape == (n, t - 1, 4)
  np.testing.assert_array_equal(traj.index, np.arange(n))
  np.testing.assert_array_equal(traj.environment, [0, 1, 2, 3, 0, 1])  # round robin
  np.testing.assert_array_equal(traj.scores[0], [0.0, 0.25, 0.5, 0.75, 1.0])
  for i in range(n):
    k = int(traj.num_objects[i])
    assert (traj.categories[i, :k] >= 0).all() and (traj.categories[i, k:] == -1).all()
    assert (traj.poses[i, :, k:] == 0).all()
    tpl = m["templates"][int(traj.template[i])]
    assert tpl["environment"] == names.BASE_ENVIRONMENTS[traj.environment[i]]
    assert sorted(tpl["categories"]) == sorted(m["categories"][c]
                                               for c in traj.categories[i, :k])
    assert traj.split[i] == schema.SPLITS.index(tpl["split"])
    ids = set(np.unique(traj.seg[i]))
    assert ids <= set(range(-1, k + 1)) and 0 in ids
    assert ((traj.depth[i] > 0.8) & (traj.depth[i] < 1.3)).mean() > 0.99  # metres


def test_actions_undo_the_scattering(traj):
  size, grid = (96, 128), camera.DEFAULT_GRID
  for i in range(N_TRAJ):
    for t in range(4):
      o, row, col, rot = (int(v) for v in traj.actions[i, t])
      assert 0 <= o < traj.num_objects[i]
      before, after = traj.poses[i, t], traj.poses[i, t + 1]
      changed = np.flatnonzero(np.any(before != after, axis=1))
      np.testing.assert_array_equal(changed, [o])  # exactly the action's object moved
      x, y, yaw = traj.actions_metric[i, t]
      np.testing.assert_allclose((x, y), after[o, :2], atol=1e-6)  # its place pose
      mask = traj.seg[i, t + 1] == o + 1
      assert mask.any()
      e = ellipse.fit_ellipse(mask)
      want = camera.table_to_cell(*camera.pixel_to_table(*e.center, size), size, grid)
      assert (row, col) == tuple(int(v) for v in want)
      assert rot == ellipse.rotation_bin(e.major_yaw_deg, 2)
      # the mask centroid is near the true place position (within two cells)
      cr, cc = camera.table_to_cell(x, y, size, grid)
      assert abs(int(cr) - row) <= 2 and abs(int(cc) - col) <= 2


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


def test_npz_writer_is_deterministic_and_numpy_readable(tmp_path):
  a = {"b": np.arange(6, dtype=np.int16).reshape(2, 3), "a": np.ones(4, np.float16)}
  ttu.write_npz(str(tmp_path / "x.npz"), a)
  ttu.write_npz(str(tmp_path / "y.npz"), a)
  assert (tmp_path / "x.npz").read_bytes() == (tmp_path / "y.npz").read_bytes()
  with np.load(tmp_path / "x.npz") as z:
    np.testing.assert_array_equal(z["b"], a["b"])
  with zipfile.ZipFile(tmp_path / "x.npz") as zf:
    assert zf.namelist() == ["a.npy", "b.npy"]
  assert not list(tmp_path.glob("*.tmp"))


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


@pytest.mark.slow
def test_mujoco_renderer_dataset_agrees_with_pybullet(tmp_path, data_dir):
  generate(tmp_path / "mj", renderer="mujoco", trajectories=2)
  a, b = store.load(tmp_path / "mj"), store.load(data_dir)
  assert store.read_manifest(tmp_path / "mj")["renderer"] == "mujoco"
  np.testing.assert_array_equal(a.poses, b.poses[:2])  # the same scenes
  assert (a.seg != b.seg[:2]).mean() < 0.01  # drawn nearly alike


def test_tidiness_labels_are_eq_2():
  # ψ_t = (t - 1) / (T - 1): T = 5 gives quarters, T = 2 the two ends.
  np.testing.assert_array_equal(ttu.tidiness_labels(5), [0.0, 0.25, 0.5, 0.75, 1.0])
  np.testing.assert_array_equal(ttu.tidiness_labels(2), [0.0, 1.0])
  assert ttu.tidiness_labels(3).dtype == np.float32
  with pytest.raises(schema.DatasetError, match="T >= 2"):
    ttu.tidiness_labels(1)


# ------------------------------------------------------------------ workers and parts

def test_workers_default_to_the_cores_this_process_may_use(monkeypatch):
  monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 3, 5}, raising=False)
  assert ttu.local_cores() == 3 and ttu.check_workers(None) == 3
  assert ttu.check_workers(2) == 2
  for bad in (0, -1, 1.5, True):
    with pytest.raises(schema.DatasetError, match="workers"):
      ttu.check_workers(bad)


def test_part_shards_are_disjoint_and_cover_every_shard():
  for num_shards in (1, 3, 7, 10):
    cfg = ttu.GenerateConfig(trajectories=num_shards * 2, shard_size=2)
    for n in (1, 2, 3, 4, 12):
      got = [k for i in range(1, n + 1) for k in ttu.part_shards(cfg, (i, n))]
      assert got == list(range(num_shards)), (num_shards, n)
  cfg = ttu.GenerateConfig(trajectories=6, shard_size=2)  # 3 shards in 2 parts: 1 and 2
  assert list(ttu.part_shards(cfg, (1, 2))) == [0]
  assert list(ttu.part_shards(cfg, (2, 2))) == [1, 2]
  for bad in ((0, 2), (3, 2), (1, 0), (1,), "1/2", (1.0, 2)):
    with pytest.raises(schema.DatasetError, match="part"):
      ttu.check_part(bad)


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
    ttu.merge(str(a))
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
    ttu.merge(str(a))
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
