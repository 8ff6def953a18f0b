"""A sweep's heatmaps land beside its JSON, one per K, written whole."""

import os

from tsjax.eval import plots, report


def test_plot_sweep_writes_one_heatmap_per_k(tmp_path):
  row = {"success_ci": [0.0, 1.0], "judge_success_rate": 0.0, "length": None,
         "collisions": 0.0, "episodes": 1}
  res = {"grid": {"c": [0.5, 2.0], "lam": [0.0], "K": [4, 8]},
         "settings": [{**row, "K": k, "c": c, "lam": 0.0, "success_rate": 1.0 if c > 1 else 0.0,
                       "tidiness": None if k == 8 else 0.7}
                      for k in (4, 8) for c in (0.5, 2.0)]}
  out = tmp_path / "sweep.json"
  paths = plots.plot_sweep(res, str(out))
  want = report.sweep_heatmap_paths(str(out), (4, 8))
  assert paths == [want[4], want[8]]
  assert sorted(os.listdir(tmp_path)) == ["sweep_K4.png", "sweep_K8.png"]
  for p in paths:
    with open(p, "rb") as f:
      assert f.read(8) == b"\x89PNG\r\n\x1a\n"
