"""A re-export of ``tsjax.policy`` (and of ``IQLConfig`` and its presets from
``tsjax.config``) under the names of ``tsjax.iql``, for the modules not yet moved to them."""

from tsjax.config import IQLConfig, PolicyError
from tsjax.config import policy_paper as paper
from tsjax.config import policy_quick as quick
from tsjax.config import policy_tiny as tiny
from tsjax.policy import (MASKED, IQLState, Network, OfflineData, PolicyCache, batch_logits,
                          evaluate_policy, fit, init, load_policy, load_state, make_prior_fn,
                          masked_log_softmax, placement_metrics, policy_logits, pool_scene,
                          prepare, prepare_data, removed_images, save_state, train_policy,
                          train_step, update_actor, update_q, update_v)

__all__ = [
    "IQLConfig", "IQLState", "Network", "OfflineData", "PolicyCache", "PolicyError", "MASKED",
    "quick", "paper", "tiny", "init", "policy_logits", "batch_logits", "make_prior_fn",
    "prepare", "removed_images", "pool_scene", "masked_log_softmax", "update_v",
    "update_actor", "update_q", "train_step", "prepare_data", "fit", "evaluate_policy",
    "placement_metrics", "train_policy", "load_policy", "save_state", "load_state",
]
