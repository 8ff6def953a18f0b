import jax
import jax.numpy as jnp
import numpy as np

from tsjax.mcts import selection, tree as tree_lib
from tsjax.types import ROOT


def test_uct_matches_hand_computation():
  # U = Q/N + c sqrt(2 ln N(s) / N), with N(s) = 4, c = 0.5:
  #   a0: 1.5/3 + 0.5 sqrt(2 ln 4 / 3) = 0.5 + 0.5 · 0.961346 = 0.980673
  #   a1: 0.2/1 + 0.5 sqrt(2 ln 4 / 1) = 0.2 + 0.5 · 1.665109 = 1.032554
  #   a2: no visits, counted as one:   0.0 + 0.5 · 1.665109 = 0.832555
  u = selection.uct(jnp.array([1.5, 0.2, 0.0]), jnp.array([3, 1, 0]), jnp.int32(4),
                    jnp.float32(0.5))
  np.testing.assert_allclose(np.asarray(u), [0.980673, 1.032554, 0.832555], atol=1e-5)


def _tree():
  """Root with 3 candidates: 0 and 1 expanded (nodes 1, 2), 2 invalid; node 1 has two
  valid candidates, the first made (node 3), the second unexpanded."""
  t = jax.tree.map(np.array, tree_lib.init(np.zeros((2, 3), np.int32), num_nodes=4,
                                           num_candidates=3))
  t.child_action[:3] = [[0, 1, 1, 0], [1, 2, 2, 1], [-1, -1, -1, -1]]
  t.child_valid[:3] = [True, True, False]
  t.expanded[:] = True
  t.parent[1:3], t.parent_candidate[1:3], t.depth[1:3] = ROOT, [0, 1], 1
  t.parent[3], t.parent_candidate[3], t.depth[3] = 1, 0, 2
  t.child_index[ROOT, :2] = [1, 2]
  t.child_index[1, 0] = 3
  t.visits[:3] = [4, 3, 1]
  t.child_visits[ROOT, :2] = [3, 1]
  t.child_value_sum[ROOT, :2] = [1.5, 0.2]
  return t


select_candidate = jax.jit(selection.select_candidate)
select = jax.jit(selection.select, static_argnums=2)


def test_select_candidate_prefers_unexpanded_then_uct():
  t = _tree()
  # Root: both valid candidates expanded -> UCT: a1 (1.0326) beats a0 (0.9807) at c = 0.5,
  # a0 wins at c = 0.1 (0.5 + 0.096 > 0.2 + 0.167).
  assert tuple(map(int, select_candidate(t, ROOT, 0.5))) == (1, False)
  assert tuple(map(int, select_candidate(t, ROOT, 0.1))) == (0, False)
  # Node 1: candidate 1 is the first unexpanded one.
  assert tuple(map(int, select_candidate(t, 1, 0.1))) == (1, True)


def test_select_descends_to_the_first_unexpanded_edge():
  t = _tree()
  sel = select(t, 0.1, 3)
  assert int(sel.node) == 1 and int(sel.candidate) == 1 and bool(sel.fresh)
  np.testing.assert_array_equal(np.asarray(sel.path_nodes), [ROOT, 1, -1])
  np.testing.assert_array_equal(np.asarray(sel.path_candidates)[:2], [0, 1])
  # At c = 0.5 it goes to node 2, whose candidates are all unexpanded: the first.
  sel = select(t, 0.5, 3)
  assert int(sel.node) == 2 and int(sel.candidate) == 0 and bool(sel.fresh)


def test_select_stops_at_a_terminal_node():
  t = _tree()
  t.child_valid[2] = False
  t.terminal[2] = True
  sel = select(t, 0.5, 3)
  assert int(sel.node) == 2 and not bool(sel.fresh)
  np.testing.assert_array_equal(np.asarray(sel.path_nodes), [ROOT, -1, -1])


def test_backup_helpers():
  t = _tree()
  nodes, cands = np.array([ROOT, 1, -1]), np.array([0, 1, 0])
  t2 = jax.jit(lambda tr: tree_lib.add_value(tree_lib.add_visits(tr, nodes, cands, 3),
                                             nodes, cands, 0.25))(t)
  assert int(t2.child_visits[ROOT, 0]) == 4 and int(t2.child_visits[1, 1]) == 1
  assert int(t2.visits[ROOT]) == 5 and int(t2.visits[1]) == 4 and int(t2.visits[3]) == 1
  np.testing.assert_allclose(float(t2.child_value_sum[ROOT, 0]), 1.75)
  np.testing.assert_allclose(float(t2.child_value_sum[1, 1]), 0.25)
  assert int(t2.child_visits.sum()) == int(t.child_visits.sum()) + 2  # nothing else moved
