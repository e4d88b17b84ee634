"""The PPO update and the fully scanned training run.

One update is rollout → GAE → (demo slot) → advantage normalisation → epochs × minibatches of Adam steps
→ observation statistics, all inside one traced function of a named `Carry`. `make_train` scans it over
``num_updates``, so a whole run is a pure function of a key and `HParams`:
``jax.jit(jax.vmap(train))(keys, stacked_hparams)`` runs many seeds and settings as one program.
A driver that evaluates and checkpoints between chunks uses the pieces of `make_ppo` instead: the
`Carry` holds everything a run needs to continue exactly (parameters, optimizer state, normaliser,
counters, env states and the PRNG key).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import optax
from flax import struct

from winjax.ppo.config import HParams, PPOConfig
from winjax.ppo.demo import STRATEGIES, DemoSet, demo_slot, fill_slot
from winjax.ppo.losses import Batch, LossStats, compute_gae, normalize_advantage, ppo_loss
from winjax.ppo.networks import ActionDist, Networks, Params, make_networks
from winjax.ppo.normalize import ObsStats, init_obs_stats, update_obs_stats
from winjax.ppo.rollout import EpisodeTracker, Transition, rollout
from winjax.types import Env, EnvState


@struct.dataclass
class LearnerState:
    """What learning changes.

    Attributes:
        params: network parameters.
        opt_state: per-network optax states (``Params(policy=..., value=...)``).
        obs_stats: observation normaliser.
        update_idx: i32[]: updates done so far (the next update has this index). Env steps are
            ``update_idx * PPOConfig.env_steps_per_update``, computed on the host to avoid int32 wrap.
    """

    params: Params
    opt_state: Params
    obs_stats: ObsStats
    update_idx: jax.Array


@struct.dataclass
class Carry:
    """Everything one update reads and writes: checkpoint this to resume a run exactly.

    Attributes:
        learner: `LearnerState`.
        env_state: ``EnvState`` with leading axis ``num_envs``.
        tracker: running return and length of each env's current episode (training statistics).
        key: PRNG key for the next update.
    """

    learner: LearnerState
    env_state: EnvState
    tracker: EpisodeTracker
    key: jax.Array


@struct.dataclass
class UpdateMetrics:
    """Scalars recorded for one update (with a leading ``[num_updates]`` axis from `make_train`).

    Loss statistics are means over the minibatch steps that were applied. ``demo_*`` are over demo
    rows only (0 when there are none); ``approx_kl`` and ``clip_frac`` over agent rows only.

    Attributes:
        update_idx: index of this update.
        episodes: episodes that finished during the rollout.
        episode_return: mean undiscounted return of those episodes (0 if none).
        episode_length: their mean length.
        reward_mean: mean reward per step of the rollout.
        policy_loss, value_loss, entropy, approx_kl, clip_frac: loss statistics.
        grad_norm: mean global gradient norm before clipping.
        explained_variance: ``1 - Var(R - V) / Var(R)`` on agent rows.
        policy_std: mean standard deviation of the policy at the end of the update.
        sgd_steps: minibatch steps applied (fewer than epochs × minibatches after a KL stop).
        kl_stopped: the target-KL rule stopped this update early.
        demo_active: ``update_idx < hp.demo_updates`` (and demos were given).
        demo_rows: demo rows in the batch.
        demo_ratio: mean importance ratio π(a|s) / μ(a|s) of demo rows.
        demo_clip_frac: fraction of demo rows whose ratio lies outside [1 - ε, 1 + ε].
        demo_abs_adv: mean |advantage| of demo rows as the loss saw it (after normalisation).
        demo_abs_adv_raw: the same before normalisation.
        nonfinite_rows: rollout rows with a non-finite reward or observation (left out of training).
        nonfinite_grads: minibatch steps skipped because the gradient was not finite.
        env_nonfinite_resets: episodes the env reset because its physics went non-finite.
    """

    update_idx: jax.Array
    episodes: jax.Array
    episode_return: jax.Array
    episode_length: jax.Array
    reward_mean: jax.Array
    policy_loss: jax.Array
    value_loss: jax.Array
    entropy: jax.Array
    approx_kl: jax.Array
    clip_frac: jax.Array
    grad_norm: jax.Array
    explained_variance: jax.Array
    policy_std: jax.Array
    sgd_steps: jax.Array
    kl_stopped: jax.Array
    demo_active: jax.Array
    demo_rows: jax.Array
    demo_ratio: jax.Array
    demo_clip_frac: jax.Array
    demo_abs_adv: jax.Array
    demo_abs_adv_raw: jax.Array
    nonfinite_rows: jax.Array
    nonfinite_grads: jax.Array
    env_nonfinite_resets: jax.Array


@struct.dataclass
class TrainResult:
    """Result of `make_train`: the final carry (to continue or save) and per-update metrics."""

    carry: Carry
    metrics: UpdateMetrics

    @property
    def learner(self) -> LearnerState:
        return self.carry.learner


@struct.dataclass
class _SgdState:
    params: Params
    opt_state: Params
    stopped: jax.Array


@struct.dataclass
class _StepRecord:
    stats: LossStats
    grad_norm: jax.Array
    applied: jax.Array
    nonfinite_grad: jax.Array


def _optimizer(lr: jax.Array, max_grad_norm: jax.Array, eps: float) -> optax.GradientTransformation:
    # Built inside the traced update from traced hyperparameters; its state does not depend on them.
    return optax.chain(
        optax.clip_by_global_norm(max_grad_norm), optax.scale_by_adam(eps=eps), optax.scale(-lr)
    )


def _flatten_env_major(x: jax.Array) -> jax.Array:
    """``[T, B, ...] -> [B * T, ...]``: each env's unroll stays contiguous (the slot is the tail)."""
    return jnp.swapaxes(x, 0, 1).reshape((-1,) + x.shape[2:])


def _agent_batch(traj: Transition, advantage: jax.Array, returns: jax.Array) -> Batch:
    flat = _flatten_env_major
    return Batch(
        obs=flat(traj.obs),
        action=flat(traj.action),
        log_prob=flat(traj.log_prob),
        value=flat(traj.value),
        advantage=flat(advantage),
        returns=flat(returns),
        weight=flat(traj.finite).astype(jnp.float32),
        is_demo=jnp.zeros(traj.done.shape[0] * traj.done.shape[1], bool),
    )


def _mean(x: jax.Array, w: jax.Array) -> jax.Array:
    return jnp.sum(w * x) / jnp.maximum(jnp.sum(w), 1.0)


def _explained_variance(batch: Batch) -> jax.Array:
    w = batch.weight * (1.0 - batch.is_demo.astype(jnp.float32))
    ret_mean = _mean(batch.returns, w)
    var_ret = _mean(jnp.square(batch.returns - ret_mean), w)
    err = batch.returns - batch.value
    var_err = _mean(jnp.square(err - _mean(err, w)), w)
    return 1.0 - var_err / jnp.maximum(var_ret, 1e-8)


@dataclasses.dataclass(frozen=True, eq=False)
class PPO:
    """The pure pieces of a PPO run for one env, config and (optional) demo set.

    Build with `make_ppo`. ``init``, ``prepare_demos``, ``update`` and ``train`` are pure and traceable;
    the caller jits (and vmaps) them.
    """

    env: Env
    config: PPOConfig
    networks: Networks
    demos: DemoSet | None

    def init(self, key: jax.Array, hp: HParams) -> Carry:
        """Initial carry: fresh networks, optimizer, normaliser and ``num_envs`` reset envs."""
        key_params, key_env, key_run = jax.random.split(key, 3)
        params = self.networks.init(key_params, hp.init_log_std)
        opt = _optimizer(jnp.float32(0.0), jnp.float32(1.0), self.config.adam_eps)
        learner = LearnerState(
            params=params,
            opt_state=Params(policy=opt.init(params.policy), value=opt.init(params.value)),
            obs_stats=init_obs_stats(self.env.observation_size),
            update_idx=jnp.zeros((), jnp.int32),
        )
        env_state = jax.vmap(self.env.reset)(jax.random.split(key_env, self.config.num_envs))
        return Carry(
            learner=learner,
            env_state=env_state,
            tracker=EpisodeTracker.zeros(self.config.num_envs),
            key=key_run,
        )

    def prepare_demos(self, hp: HParams) -> Batch | None:
        """Rows of demo ``hp.demo_index`` with the strategy's fields (once per run); None without demos."""
        if self.demos is None:
            return None
        strategy = STRATEGIES[self.config.demo_strategy]
        return strategy.prepare(self.demos, hp, self.networks)

    def update(
        self, carry: Carry, hp: HParams, demo_rows: Batch | None = None
    ) -> tuple[Carry, UpdateMetrics]:
        """One PPO update.

        Args:
            carry: the run's state.
            hp: hyperparameters.
            demo_rows: ``prepare_demos(hp)`` (required when the run has demos).

        Returns:
            The next carry and this update's metrics.
        """
        cfg = self.config
        learner = carry.learner
        params, stats = learner.params, learner.obs_stats
        # The same four keys with or without demos, so that N = 0 reproduces M1 bit for bit.
        key_next, key_rollout, key_sgd, key_demo = jax.random.split(carry.key, 4)

        with jax.named_scope("ppo/rollout"):
            out = rollout(
                self.env,
                self.networks,
                params,
                stats,
                carry.env_state,
                carry.tracker,
                key_rollout,
                cfg.unroll_length,
            )
        traj = out.transitions
        with jax.named_scope("ppo/gae"):
            gae = compute_gae(
                traj.reward,
                traj.value,
                traj.next_value,
                traj.done,
                traj.truncated,
                hp.gamma,
                hp.gae_lambda,
                valid=traj.finite,
            )
            batch = _agent_batch(traj, gae.advantage, gae.returns)

        demo_active = jnp.zeros((), bool)
        if self.demos is not None:
            if demo_rows is None:
                raise ValueError("this run has demos: pass demo_rows=ppo.prepare_demos(hp)")
            with jax.named_scope("ppo/demo"):
                slot = demo_slot(
                    STRATEGIES[cfg.demo_strategy],
                    demo_rows,
                    key_demo,
                    hp,
                    learner.update_idx,
                    cfg.demo_slot,
                    params,
                    stats,
                    self.networks,
                )
                batch = fill_slot(batch, slot)
                demo_active = learner.update_idx < hp.demo_updates
        demo_w = batch.weight * batch.is_demo.astype(jnp.float32)
        demo_abs_adv_raw = _mean(jnp.abs(batch.advantage), demo_w)
        if cfg.normalize_advantage:
            batch = batch.replace(advantage=normalize_advantage(batch.advantage, batch.weight))

        with jax.named_scope("ppo/sgd"):
            sgd, records = self._epochs(params, learner.opt_state, stats, batch, hp, key_sgd)

        with jax.named_scope("ppo/obs_stats"):
            # Updated after the epochs: the loss must normalise as the rollout did (ratio 1 at start).
            obs_stats = stats
            if cfg.normalize_obs:
                obs_stats = update_obs_stats(
                    stats, _flatten_env_major(traj.obs), _flatten_env_major(traj.finite)
                )

        applied = records.applied.astype(jnp.float32)
        demo_steps = applied * records.stats.demo_rows
        st = records.stats
        ep = out.stats
        n_episodes = jnp.maximum(ep.episodes, 1)
        env_resets = jnp.sum(out.env_state.nonfinite - carry.env_state.nonfinite)
        metrics = UpdateMetrics(
            update_idx=learner.update_idx,
            episodes=ep.episodes,
            episode_return=ep.return_sum / n_episodes,
            episode_length=ep.length_sum / n_episodes,
            reward_mean=_mean(traj.reward, traj.finite.astype(jnp.float32)),
            policy_loss=_mean(st.policy_loss, applied),
            value_loss=_mean(st.value_loss, applied),
            entropy=_mean(st.entropy, applied),
            approx_kl=_mean(st.approx_kl, applied),
            clip_frac=_mean(st.clip_frac, applied),
            grad_norm=_mean(records.grad_norm, applied),
            explained_variance=_explained_variance(batch),
            policy_std=jnp.mean(jnp.exp(sgd.params.policy["params"]["log_std"])),
            sgd_steps=jnp.sum(records.applied.astype(jnp.int32)),
            kl_stopped=sgd.stopped,
            demo_active=demo_active,
            demo_rows=jnp.sum(demo_w).astype(jnp.int32),
            demo_ratio=_mean(st.demo_ratio, demo_steps),
            demo_clip_frac=_mean(st.demo_clip_frac, demo_steps),
            demo_abs_adv=_mean(jnp.abs(batch.advantage), demo_w),
            demo_abs_adv_raw=demo_abs_adv_raw,
            nonfinite_rows=jnp.sum((~traj.finite).astype(jnp.int32)),
            nonfinite_grads=jnp.sum(records.nonfinite_grad.astype(jnp.int32)),
            env_nonfinite_resets=env_resets.astype(jnp.int32),
        )
        learner = LearnerState(
            params=sgd.params,
            opt_state=sgd.opt_state,
            obs_stats=obs_stats,
            update_idx=learner.update_idx + 1,
        )
        next_carry = Carry(learner=learner, env_state=out.env_state, tracker=out.tracker, key=key_next)
        return next_carry, metrics

    def _epochs(
        self,
        params: Params,
        opt_state: Params,
        obs_stats: ObsStats,
        batch: Batch,
        hp: HParams,
        key: jax.Array,
    ) -> tuple[_SgdState, _StepRecord]:
        """``num_epochs`` shuffled passes of ``num_minibatches`` steps; records are ``[E, M]``."""
        cfg = self.config
        policy_opt = _optimizer(hp.policy_lr, hp.max_grad_norm, cfg.adam_eps)
        value_opt = _optimizer(hp.value_lr, hp.max_grad_norm, cfg.adam_eps)
        grad_fn = jax.value_and_grad(ppo_loss, has_aux=True)

        def minibatch_step(state: _SgdState, mb: Batch):
            (_, stats), grads = grad_fn(state.params, self.networks, obs_stats, mb, hp, cfg.clip_value)
            grad_norm = optax.tree.norm(grads)
            stop = state.stopped
            if cfg.target_kl is not None:
                # Spinning Up's rule: measured at the current parameters, before stepping.
                stop = stop | (stats.approx_kl > 1.5 * cfg.target_kl)
            finite = jnp.isfinite(grad_norm)
            apply = ~stop & finite
            up_p, os_p = policy_opt.update(grads.policy, state.opt_state.policy, state.params.policy)
            up_v, os_v = value_opt.update(grads.value, state.opt_state.value, state.params.value)
            stepped_params = Params(
                policy=optax.apply_updates(state.params.policy, up_p),
                value=optax.apply_updates(state.params.value, up_v),
            )
            stepped_opt = Params(policy=os_p, value=os_v)
            pick = lambda new, old: jnp.where(apply, new, old)  # noqa: E731
            next_state = _SgdState(
                params=jax.tree.map(pick, stepped_params, state.params),
                opt_state=jax.tree.map(pick, stepped_opt, state.opt_state),
                stopped=stop,
            )
            return next_state, _StepRecord(stats, grad_norm, apply, ~finite)

        def epoch(state: _SgdState, key_epoch: jax.Array):
            perm = jax.random.permutation(key_epoch, cfg.batch_size)
            shape = (cfg.num_minibatches, cfg.minibatch_size)
            minibatches = jax.tree.map(lambda x: x[perm].reshape(shape + x.shape[1:]), batch)
            return jax.lax.scan(minibatch_step, state, minibatches)

        start = _SgdState(params=params, opt_state=opt_state, stopped=jnp.zeros((), bool))
        return jax.lax.scan(epoch, start, jax.random.split(key, cfg.num_epochs))

    def train(self, key: jax.Array, hp: HParams) -> TrainResult:
        """A whole run of ``num_updates`` updates, scanned: a pure function of ``(key, hp)``."""
        carry = self.init(key, hp)
        demo_rows = self.prepare_demos(hp)

        def body(c: Carry, _) -> tuple[Carry, UpdateMetrics]:
            return self.update(c, hp, demo_rows)

        carry, metrics = jax.lax.scan(body, carry, None, length=self.config.num_updates)
        return TrainResult(carry=carry, metrics=metrics)

    def dist(self, learner: LearnerState, obs: jax.Array) -> ActionDist:
        """The policy's action distribution for observations ``[..., obs]``."""
        return self.networks.dist(learner.params.policy, learner.obs_stats, obs)

    def act(self, learner: LearnerState, obs: jax.Array, key: jax.Array | None = None) -> jax.Array:
        """Env actions in [-1, 1] for ``[..., obs]``: deterministic (the mode) when ``key`` is None."""
        dist = self.dist(learner, obs)
        return dist.mode() if key is None else dist.to_env(dist.sample(key))

    def value(self, learner: LearnerState, obs: jax.Array) -> jax.Array:
        """State values ``[...]`` for observations ``[..., obs]``."""
        return self.networks.value(learner.params.value, learner.obs_stats, obs)


def make_ppo(env: Env, config: PPOConfig, demos: DemoSet | None = None) -> PPO:
    """Builds the PPO pieces for ``env`` (single-env functions) and ``config``.

    Args:
        env: satisfies `winjax.types.Env`.
        config: static configuration.
        demos: optional demonstrations for mode M2 (needs ``config.demo_slot > 0``).
    """
    if demos is not None:
        if config.demo_slot == 0:
            raise ValueError("demos were given but PPOConfig.demo_slot is 0")
        if config.demo_strategy not in STRATEGIES:
            raise ValueError(f"unknown demo strategy {config.demo_strategy!r}; see STRATEGIES")
        if demos.obs.shape[-1] != env.observation_size:
            raise ValueError(f"demo obs size {demos.obs.shape[-1]} != env obs size {env.observation_size}")
    networks = make_networks(config, env.observation_size, env.action_size)
    return PPO(env=env, config=config, networks=networks, demos=demos)


def make_train(env: Env, config: PPOConfig, demos: DemoSet | None = None):
    """``train(key, hp) -> TrainResult``: a whole run as one pure, jittable, vmappable function."""
    return make_ppo(env, config, demos).train


def make_update(env: Env, config: PPOConfig, demos: DemoSet | None = None):
    """``update(carry, hp, demo_rows) -> (Carry, UpdateMetrics)``, for drivers that jit chunks."""
    return make_ppo(env, config, demos).update
