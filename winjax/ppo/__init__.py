"""winjax.ppo: pure-functional PPO with demonstration injection (mode M2 of the paper).

``make_train(env, config, demos)(key, hparams)`` is a whole run; ``make_ppo`` gives its pieces.
"""

from winjax.ppo.config import PPOConfig
from winjax.ppo.demo import LOG_PROB_PAPER, DemoRows, DemoSet, demo_set_from_episodes
from winjax.ppo.hparams import HParams, stack_hparams
from winjax.ppo.losses import Batch, Gae, LossStats, compute_gae, masked_mean, normalize_advantage, ppo_loss
from winjax.ppo.networks import ActionDist, Networks, Params, make_networks
from winjax.ppo.normalize import ObsStats, init_obs_stats, normalize_obs, update_obs_stats
from winjax.ppo.rollout import EpisodeTracker, Transition, rollout
from winjax.ppo.strategies import (
    STRATEGIES,
    DemoSlot,
    ResetState,
    Strategy,
    check_strategies,
    dapg_term,
    fill_slot,
    sample_slot,
    sil_terms,
)
from winjax.ppo.train import (
    PPO,
    Carry,
    LearnerState,
    TrainResult,
    UpdateMetrics,
    make_ppo,
    make_train,
    make_update,
)

__all__ = [
    "LOG_PROB_PAPER",
    "PPO",
    "STRATEGIES",
    "ActionDist",
    "Batch",
    "Carry",
    "DemoRows",
    "DemoSet",
    "DemoSlot",
    "EpisodeTracker",
    "Gae",
    "HParams",
    "LearnerState",
    "LossStats",
    "Networks",
    "ObsStats",
    "PPOConfig",
    "ResetState",
    "Params",
    "TrainResult",
    "Strategy",
    "Transition",
    "UpdateMetrics",
    "check_strategies",
    "compute_gae",
    "dapg_term",
    "demo_set_from_episodes",
    "fill_slot",
    "init_obs_stats",
    "make_networks",
    "make_ppo",
    "make_train",
    "make_update",
    "masked_mean",
    "normalize_advantage",
    "normalize_obs",
    "ppo_loss",
    "rollout",
    "sample_slot",
    "sil_terms",
    "stack_hparams",
    "update_obs_stats",
]
