import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from policy_cases import CFG, fake_trajectories, train_step, write_dataset
from tsjax.config import PolicyError, policy_quick
from tsjax.nn import checkpoint
from tsjax.policy import cache as cache_lib
from tsjax.policy import data as data_lib
from tsjax.policy import iql, train
from tsjax.policy.network import Network
from tsjax.policy.prior import masked_log_softmax


def test_load_state_reads_a_config_saved_before_a_field_existed(tmp_path):
  """A checkpoint whose config lacks a field added since (``locate``) loads as its default;
  any real difference is still refused, by name."""
  state = iql.init(jax.random.PRNGKey(0), CFG)
  old = dataclasses.asdict(CFG)
  del old["locate"]
  path = str(tmp_path / train.CHECKPOINT)
  checkpoint.save(path, jax.device_get(state), old)
  loaded = train.load_state(path, CFG)
  assert int(loaded.step) == int(state.step)
  assert train.load_policy(path)[1] == CFG
  with pytest.raises(checkpoint.CheckpointError, match="'lr'"):
    train.load_state(path, dataclasses.replace(CFG, lr=0.5))
  # How many processes prepare the data is not what is trained: a resume may change it.
  assert int(train.load_state(path, dataclasses.replace(CFG, workers=3)).step) == 0


def test_fit_takes_the_batches_of_batch_indices_in_order_from_the_prepared_data(tmp_path):
  """``fit``'s batches (gathered and put on the device one step ahead) are the gathers of
  ``batch_indices(seed, step)`` from the step it starts at: a resumed run sees the batches
  an uninterrupted one would."""
  data_dir = write_dataset(str(tmp_path / "ds"), fake_trajectories(n=4, t=3), [0, 0, 0, 1])
  data = cache_lib.prepare_data(data_dir, CFG, "main", str(tmp_path / "cache"), progress=False)
  got = list(train._batches(data, CFG, 1))  # pylint: disable=protected-access
  assert len(got) == CFG.steps - 1
  for step, batch in zip(range(1, CFG.steps), got):
    want = data_lib.gather(data, data_lib.batch_indices(CFG.seed, step, CFG.batch, 4))
    for x, y in zip(jax.tree_util.tree_leaves(batch), jax.tree_util.tree_leaves(want)):
      np.testing.assert_array_equal(x, y)


def _store_class_names_of(path: str, module: str) -> list[str]:
  """Rewrite a policy checkpoint as if its NamedTuple classes lived in ``module`` (older
  policy checkpoints store ``tsjax.iql:IQLState``, ...).

  Returns:
    The class names stored now, sorted.
  """
  with np.load(path, allow_pickle=False) as npz:
    members = {k: npz[k] for k in npz.files}
  meta = json.loads(str(members["__meta__"][()]))
  stored = set()

  def rename(node):
    if isinstance(node, dict):
      name = node.get("namedtuple")
      if isinstance(name, str) and name.startswith("tsjax.policy."):
        node["namedtuple"] = f"{module}:{name.partition(':')[2]}"
        stored.add(node["namedtuple"])
      for v in node.values():
        rename(v)
    elif isinstance(node, list):
      for v in node:
        rename(v)

  rename(meta["structure"])
  members["__meta__"] = np.array(json.dumps(meta))
  with open(path, "wb") as f:
    np.savez(f, **members)
  return sorted(stored)


@pytest.mark.parametrize("module", ["tsjax.iql", "tsjax.module_that_does_not_exist"])
def test_checkpoints_with_other_stored_class_names_load(tmp_path, module):
  """A checkpoint names its NamedTuples by ``module:qualname``; the policy's loaders rebuild
  the types the code expects, so a checkpoint whose names point at ``tsjax.iql`` (older
  policy checkpoints) or at any module that does not exist loads."""
  state = iql.init(jax.random.PRNGKey(0), CFG)
  path = str(tmp_path / train.CHECKPOINT)
  train.save_state(path, state, CFG)
  assert _store_class_names_of(path, module) == [
      f"{module}:IQLState", f"{module}:Network", f"{module}:TrainState"]
  loaded = train.load_state(path, CFG)
  assert type(loaded) is iql.IQLState and type(loaded.actor) is iql.TrainState
  assert type(loaded.target) is Network
  for x, y in zip(jax.tree_util.tree_leaves(loaded), jax.tree_util.tree_leaves(state)):
    np.testing.assert_array_equal(x, y)
  net, cfg = train.load_policy(path)
  assert type(net) is Network and cfg == CFG
  np.testing.assert_array_equal(jax.tree_util.tree_leaves(net)[0],
                                jax.tree_util.tree_leaves(state.actor.params)[0])


def test_placement_metrics_known_answer():
  n, hg, wg, r = 2, 2, 3, 2
  valid = np.ones((2, n, hg, wg, r), bool)
  valid[:, 1, 0, 0, :] = False  # placement (1, 0, 0) invalid in both states
  valid[1, 0, 1, 2, 0] = False  # only bin 1 of (0, 1, 2) is valid in state 1
  score = np.arange(n * hg * wg, dtype=np.float32).reshape(n, hg, wg)  # higher = likelier
  logits = np.broadcast_to(score[None, ..., None], valid.shape).copy()
  lp = masked_log_softmax(jnp.asarray(logits), jnp.asarray(valid))
  # State 0: demo (1, 1, 2) holds the largest score 11 -> rank 0. State 1: demo (0, 1, 2)
  # has score 5; better valid ones are 7..11 and (1, 0, 1)=7, (1, 0, 2)=8 -> 6 better.
  action = jnp.asarray([[1, 1, 2, 0], [0, 1, 2, 0]], jnp.int32)
  metrics = jax.jit(train.placement_metrics)(lp, jnp.asarray(valid), action)
  m = {k: np.asarray(v) for k, v in metrics.items()}
  np.testing.assert_array_equal(m["top1"], [True, False])
  np.testing.assert_array_equal(m["top5"], [True, False])
  np.testing.assert_array_equal(m["object_top1"], [True, False])
  np.testing.assert_array_equal(m["demo_valid"], [True, False])  # bin 0 of state 1 invalid
  np.testing.assert_allclose(m["chance_top5"], [5 / 11, 5 / 11])  # 12 placements, 1 invalid
  np.testing.assert_allclose(m["chance_object_top1"], [0.5, 0.5])


def test_config_from_dict_refuses_unknown_keys_by_name():
  with pytest.raises(PolicyError, match="unknown key 'gama'"):
    train.config_from_dict({"gama": 0.9})
  assert train.config_from_dict(dataclasses.asdict(policy_quick())) == policy_quick()


@pytest.mark.slow  # compiles the whole IQL step (three ResNet-18 gradients): ~1-5 min here
def test_fit_resumes_from_a_checkpoint_to_the_uninterrupted_result(tmp_path):
  data_dir = write_dataset(str(tmp_path / "ds"), fake_trajectories(n=4, t=3), [0, 0, 0, 1])
  data = cache_lib.prepare_data(data_dir, CFG, "main", str(tmp_path / "cache"), progress=False)
  val = cache_lib.prepare_data(data_dir, CFG, "val", str(tmp_path / "cache"), validity=True,
                               progress=False)
  # An interrupted run (2 of its 4 steps checkpointed) resumes to the uninterrupted result.
  key = jax.random.PRNGKey(3)
  straight, _ = train.fit(CFG, data, None, key, progress=False)
  part = iql.init(key, CFG)
  for step in range(2):
    idx = data_lib.batch_indices(CFG.seed, step, CFG.batch, data.action.shape[0])
    part, _ = train_step(part, jax.device_put(data_lib.gather(data, idx)), CFG)
  resumed_dir = tmp_path / "run"
  resumed_dir.mkdir()
  train.save_state(str(resumed_dir / train.CHECKPOINT), part, CFG)
  resumed, _ = train.fit(CFG, data, str(resumed_dir), key, progress=False)
  assert int(resumed.step) == CFG.steps
  for x, y in zip(jax.tree_util.tree_leaves(straight), jax.tree_util.tree_leaves(resumed)):
    np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)
  with pytest.raises(checkpoint.CheckpointError, match="lr"):
    train.fit(dataclasses.replace(CFG, lr=0.5), data, str(resumed_dir), key, progress=False)

  net, cfg_loaded = train.load_policy(str(resumed_dir))
  assert cfg_loaded == CFG
  m = train.evaluate_policy(net.params, net.bn, val, CFG)
  assert set(m) >= {"top1", "top5", "chance_top5", "object_top1"}
  assert 0.0 <= m["top1"] <= m["top5"] <= 1.0 and m["transitions"] == val.action.shape[0]
  with pytest.raises(PolicyError, match="validity"):
    train.evaluate_policy(net.params, net.bn, data, CFG)
