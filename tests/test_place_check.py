"""experiments.place_check: paired random moves with and without the place check."""

import json
import math

import numpy as np

from experiments import place_check
from tsjax import scenarios


def test_draw_move_is_beside_a_neighbour_clear_of_the_rest_and_on_the_table():
  scene = scenarios.scenario(0, "office", 0).scene
  rng = np.random.default_rng(0)
  for _ in range(20):
    move = place_check.draw_move(rng, scene)
    assert move is not None
    o, x, y, yaw = move
    r = place_check.radius(scene.objects[o])
    assert -0.3 + r <= x <= 0.3 - r and -0.4 + r <= y <= 0.4 - r
    gaps = [math.hypot(x - k.x, y - k.y) - r - place_check.radius(k)
            for i, k in enumerate(scene.objects) if i != o]
    assert any(0.01 - 1e-9 <= g <= 0.06 + 1e-9 for g in gaps)  # beside the neighbour
    assert all(g >= 0.005 - 1e-9 for g in gaps)  # and clear of everything
    assert 0.0 <= yaw < 180.0


def test_cli_pairs_each_move_and_writes_the_summary(tmp_path):
  out = tmp_path / "pc.json"
  assert place_check.main(["--scenes", "1", "--moves", "1", "--out", str(out)]) == 0
  res = json.loads(out.read_text())
  moves, summary = res["moves"], res["summary"]
  assert summary["off"]["moves"] == summary["on"]["moves"] == len(moves) > 0
  assert summary["changed"] == sum(m["changed"] for m in moves)
  for m in moves:
    if m["changed"]:  # only a hand that hit something is turned, to one that clears
      assert m["clearance_off"] < 0.0 <= m["clearance_on"]
    else:  # executed once, counted for both
      assert m["on"] == m["off"] and m["clearance_on"] == m["clearance_off"]


def test_cli_refuses_zero_moves(tmp_path, capsys):
  out = tmp_path / "pc.json"
  assert place_check.main(["--moves", "0", "--out", str(out)]) == 2
  assert "--moves" in capsys.readouterr().err and not out.exists()
