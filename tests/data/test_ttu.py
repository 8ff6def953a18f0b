"""A TTU-style dataset's trajectories (``tsjax.data.ttu``): layout and labels, the recorded
moves, psi_t (Eq. 2), and the MuJoCo renderer's trajectories against PyBullet's."""

import numpy as np
import pytest

from tiny_dataset import N_TRAJ, generate
from tsjax import camera, ellipse, names
from tsjax.data import schema, store, ttu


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
