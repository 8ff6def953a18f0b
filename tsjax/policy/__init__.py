"""The tidying policy pi_rho, trained offline by implicit Q-learning (paper §V-A, Fig. 5(c)).

Modules, one concept each:
  * ``network``: object features, the action map, the Q and V networks (init / apply);
  * ``prior``: I_{-o} images, masked logits and the search's ``prior_fn``;
  * ``iql``: ``update_v``, ``update_actor``, ``update_q`` and the ``train_step`` (eqs. 5-7);
  * ``data``: offline transitions as compact scenes, gathered per batch and their images
    composited on the device, and the sparse reward r_t (eq. 4);
  * ``cache``: the compact scenes of a part of a dataset prepared once, on disk, and
    memory-mapped (``prepare_data``, ``load_data``);
  * ``preparation``: one dataset shard's states observed and written as a cache shard, in
    a pool of worker processes;
  * ``train``: ``fit``, checkpoints, imitation metrics and ``train_policy``.
The config, ``tsjax.config.IQLConfig``, and its presets (``policy_quick``, ...) live with
the other configs.
"""

from tsjax.config import IQLConfig, PolicyError
from tsjax.policy import cache, data, iql, network, preparation, prior, train
from tsjax.policy.cache import prepare_data
from tsjax.policy.data import OfflineData, composite, sparse_reward
from tsjax.policy.iql import IQLState, init, train_step, update_actor, update_q, update_v
from tsjax.policy.network import Network
from tsjax.policy.prior import (MASKED, PolicyCache, batch_logits, make_prior_fn,
                                masked_log_softmax, policy_logits, pool_scene, prepare,
                                removed_images)
from tsjax.policy.train import (evaluate_policy, fit, load_policy, load_state,
                                placement_metrics, save_state, train_policy)

__all__ = [
    "IQLConfig", "IQLState", "MASKED", "Network", "OfflineData", "PolicyCache", "PolicyError",
    "batch_logits", "cache", "composite", "data", "evaluate_policy", "fit", "init", "iql",
    "load_policy", "load_state", "make_prior_fn", "masked_log_softmax", "network",
    "placement_metrics", "policy_logits", "pool_scene", "prepare", "prepare_data", "preparation",
    "prior", "removed_images", "save_state", "sparse_reward", "train", "train_policy",
    "train_step", "update_actor", "update_q", "update_v",
]
