"""The PPO update and the fully scanned training run.

One update is rollout → GAE → (strategies' rows) → advantage normalisation → epochs × minibatches of
Adam steps → observation statistics, all inside one traced function of a named `Carry`. `make_train`
scans it over ``num_updates``, so a whole run is a pure function of a key and `HParams`:
``jax.jit(jax.vmap(train))(keys, stacked_hparams)`` runs many seeds and settings as one program.
A driver that evaluates and checkpoints between chunks uses the pieces of `make_ppo` instead: the
`Carry` holds everything a run needs to continue exactly (parameters, optimizer state, normaliser,
counters, env states, the strategies' state and the PRNG key).

The demonstration strategies (`winjax.ppo.strategies`) enter through their hooks only; what `PPO.update`
spells out is PPO itself.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from winjax.ppo import strategies as S
from winjax.ppo.config import PPOConfig
from winjax.ppo.demo import DemoRows, DemoSet, prepare_rows
from winjax.ppo.hparams import HParams, check_hparams
from winjax.ppo.losses import (
    Batch,
    LossStats,
    compute_gae,
    masked_mean,
    normalize_advantage,
    optimizer,
    ppo_loss,
)
from winjax.ppo.networks import ActionDist, Networks, Params, make_networks
from winjax.ppo.normalize import ObsStats, init_obs_stats, update_obs_stats
from winjax.ppo.rollout import EpisodeTracker, Transition, rollout
from winjax.ppo.strategies.warmstart import warm_start
from winjax.types import Env, EnvState

UpdateMetrics = dict[str, jax.Array]
"""One update's scalars by namespaced name (a leading ``[num_updates]`` axis from `make_train`).

Loss statistics are means over the minibatch steps that were applied.

- ``train/``: ``update_idx``; ``episodes`` finished during the rollout, their mean undiscounted
  ``episode_return`` and ``episode_length`` (0 if none); ``reward_mean`` per step of the rollout.
- ``ppo/``: ``policy_loss``, ``value_loss``, ``entropy``, ``approx_kl`` and ``clip_frac`` (agent rows
  only); ``grad_norm`` (mean global norm before clipping); ``explained_variance`` ``1 - Var(R - V) /
  Var(R)`` on agent rows; ``policy_std`` at the end of the update; ``sgd_steps`` applied (fewer than
  epochs × minibatches after a KL stop); ``kl_stopped``.
- ``demo/``: the batch's demo rows: ``active`` (``update_idx < hp.demo.updates`` and demos were
  given), ``rows``, ``ratio`` π(a|s) / μ(a|s), ``clip_frac`` (ratio outside [1 - ε, 1 + ε]),
  ``abs_adv`` and ``adv_mean`` as the loss saw them (after normalisation), ``abs_adv_raw`` and
  ``adv_raw_mean`` before; and the slot strategies' diagnostics at the parameters that start the
  update (``PPOConfig.demo_diagnostics``): ``log_ratio_mean``, ``log_ratio_std``, nearest-rank
  quantiles ``ratio_q10``, ``ratio_q50``, ``ratio_q90``, ``clip_frac_start`` and ``grad_share``
  ``|∇ S_demo| / |∇ S|`` of the clipped surrogate S.
- ``dapg/``: ``loss`` (weighted) and ``weight`` ``λ0 λ1^k``; ``sil/``: ``loss`` and ``rows`` (demo rows and
  successful agent rows per step).
- ``reset/``: ``starts`` (episodes started from a demo state during the rollout), ``ended`` of the
  demo-started episodes and how they ended: ``successes`` (installed), ``collisions`` (terminated
  otherwise) and ``timeouts`` (cut at their horizon), ``picked`` (those of them that had picked the
  window up), the curriculum's ``frontier`` (demo steps back from the
  demo's end) and ``frontier_rate`` (success rate there since it last moved) after this update,
  ``forward`` (updates into the forward phase, -1: still moving back) and ``probability`` p_k.
- ``health/``: ``nonfinite_rows`` (rollout rows with a non-finite reward or observation, left out of
  training), ``nonfinite_grads`` (minibatch steps skipped), ``env_nonfinite_resets`` (episodes the env
  reset because its physics went non-finite), ``nonfinite_actions`` (env steps whose action had a NaN
  or inf entry: the env sanitises them, so only this count shows that the policy emits them).

Every program records every strategy's names (a strategy that is absent records its neutral values);
`winjax.ppo.records.flat_metrics` gives the flat names of the run files (``demo_rows``, ``reset_back``).
"""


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
        strategy_state: the demo strategies' parts of the carry by name (the ``reset`` curriculum's
            `ResetState`); None when none keeps any.
    """

    learner: LearnerState
    env_state: EnvState
    tracker: EpisodeTracker
    key: jax.Array
    strategy_state: dict[str, Any] | None = None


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
    added: dict[str, jax.Array]
    grad_norm: jax.Array
    applied: jax.Array
    nonfinite_grad: jax.Array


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


def _explained_variance(batch: Batch) -> jax.Array:
    w = batch.weight * (1.0 - batch.is_demo.astype(jnp.float32))
    ret_mean = masked_mean(batch.returns, w)
    var_ret = masked_mean(jnp.square(batch.returns - ret_mean), w)
    err = batch.returns - batch.value
    var_err = masked_mean(jnp.square(err - masked_mean(err, w)), w)
    return 1.0 - var_err / jnp.maximum(var_ret, 1e-8)


def _neutral_metrics() -> UpdateMetrics:
    """Every registered strategy's metrics at the values of a run without it."""
    out: UpdateMetrics = {}
    for strategy in S.STRATEGIES.values():
        for name, value in strategy.metrics.items():
            out.setdefault(name, jnp.asarray(value))
    return out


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

    @property
    def strategies(self) -> tuple[str, ...]:
        """The demo strategies of this run (``PPOConfig.demo_strategies``)."""
        return self.config.demo_strategies

    @property
    def _hooks(self) -> tuple[tuple[str, S.Strategy], ...]:
        """The strategies that act: those of the config, in registry order, when the run has demos."""
        return S.in_order(self.strategies) if self.demos is not None else ()

    def init(self, key: jax.Array, hp: HParams) -> Carry:
        """Initial carry: fresh networks, optimizer, normaliser and ``num_envs`` reset envs."""
        check_hparams(hp)  # where the values are concrete; traced ones pass
        key_params, key_env, key_run = jax.random.split(key, 3)
        params = self.networks.init(key_params, hp.init_log_std)
        opt = optimizer(jnp.float32(0.0), jnp.float32(1.0), self.config.adam_eps)
        learner = LearnerState(
            params=params,
            opt_state=Params(policy=opt.init(params.policy), value=opt.init(params.value)),
            obs_stats=init_obs_stats(self.env.observation_size),
            update_idx=jnp.zeros((), jnp.int32),
        )
        env_state = jax.vmap(self.env.reset)(jax.random.split(key_env, self.config.num_envs))
        if self.demos is not None and (self.config.bc_steps or self.config.critic_steps):
            learner = warm_start(self, learner, hp)
        states = {}
        for name, strategy in self._hooks:
            env_state, state = strategy.init(self, env_state, hp, key_env)
            if state is not None:
                states[name] = state
        return Carry(
            learner=learner,
            env_state=env_state,
            tracker=EpisodeTracker.zeros(self.config.num_envs),
            key=key_run,
            strategy_state=states or None,
        )

    def prepare_demos(self, hp: HParams) -> DemoRows | None:
        """Rows of demo ``hp.demo.index`` with their stored fields (once per run); None without demos.

        A `DemoRows` (a `Batch` with what recomputing needs); slot strategies recompute per update.
        """
        return None if self.demos is None else prepare_rows(self.demos, hp, self.networks)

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
        params, stats, k = learner.params, learner.obs_stats, learner.update_idx
        # The same four keys with or without demos, so that N = 0 reproduces M1 bit for bit.
        key_next, key_rollout, key_sgd, key_demo = jax.random.split(carry.key, 4)
        if self.demos is not None and demo_rows is None:
            raise ValueError("this run has demos: pass demo_rows=ppo.prepare_demos(hp)")
        hooks = self._hooks
        states = dict(carry.strategy_state or {})
        metrics = _neutral_metrics()

        restart = None
        for name, strategy in hooks:
            r = strategy.restart(self, states.get(name), hp, k, key_demo)
            if r is not None:
                restart, restart_owner = r, strategy
                metrics.update(r.metrics)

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
                restart=None if restart is None else restart.hook,
                restart_carry=None if restart is None else restart.carry,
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

        with jax.named_scope("ppo/demo"):
            for _, strategy in hooks:
                batch = strategy.fill(self, batch, demo_rows, key_demo, hp, k, params, stats)
        demo_w = batch.weight * batch.is_demo.astype(jnp.float32)
        demo_abs_adv_raw = masked_mean(jnp.abs(batch.advantage), demo_w)
        demo_adv_raw_mean = masked_mean(batch.advantage, demo_w)
        if cfg.normalize_advantage:
            batch = batch.replace(advantage=normalize_advantage(batch.advantage, batch.weight))

        for _, strategy in hooks:
            metrics.update(strategy.diagnose(self, params, stats, batch, hp))
        extras = {}
        for name, strategy in hooks:
            extra = strategy.row_extra(self, traj, batch)
            if extra is not None:
                extras[name] = extra

        with jax.named_scope("ppo/sgd"):
            sgd, records = self._epochs(
                params, learner.opt_state, stats, batch, hp, key_sgd, demo_rows, k, extras
            )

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
        for name, strategy in hooks:
            restart_carry = out.restart_carry if restart is not None and strategy is restart_owner else None
            state, own = strategy.finish(self, states.get(name), restart_carry, hp, k)
            if state is not None:
                states[name] = state
            metrics.update(own)
        metrics.update({name: masked_mean(value, applied) for name, value in records.added.items()})
        metrics.update(
            {
                "train/update_idx": k,
                "train/episodes": ep.episodes,
                "train/episode_return": ep.return_sum / n_episodes,
                "train/episode_length": ep.length_sum / n_episodes,
                "train/reward_mean": masked_mean(traj.reward, traj.finite.astype(jnp.float32)),
                "ppo/policy_loss": masked_mean(st.policy_loss, applied),
                "ppo/value_loss": masked_mean(st.value_loss, applied),
                "ppo/entropy": masked_mean(st.entropy, applied),
                "ppo/approx_kl": masked_mean(st.approx_kl, applied),
                "ppo/clip_frac": masked_mean(st.clip_frac, applied),
                "ppo/grad_norm": masked_mean(records.grad_norm, applied),
                "ppo/explained_variance": _explained_variance(batch),
                "ppo/policy_std": jnp.mean(jnp.exp(sgd.params.policy["params"]["log_std"])),
                "ppo/sgd_steps": jnp.sum(records.applied.astype(jnp.int32)),
                "ppo/kl_stopped": sgd.stopped,
                "demo/active": (k < hp.demo.updates) & (self.demos is not None),
                "demo/rows": jnp.sum(demo_w).astype(jnp.int32),
                "demo/ratio": masked_mean(st.demo_ratio, demo_steps),
                "demo/clip_frac": masked_mean(st.demo_clip_frac, demo_steps),
                "demo/abs_adv": masked_mean(jnp.abs(batch.advantage), demo_w),
                "demo/abs_adv_raw": demo_abs_adv_raw,
                "demo/adv_mean": masked_mean(batch.advantage, demo_w),
                "demo/adv_raw_mean": demo_adv_raw_mean,
                "health/nonfinite_rows": jnp.sum((~traj.finite).astype(jnp.int32)),
                "health/nonfinite_grads": jnp.sum(records.nonfinite_grad.astype(jnp.int32)),
                "health/env_nonfinite_resets": env_resets.astype(jnp.int32),
                "health/nonfinite_actions": ep.nonfinite_actions,
            }
        )
        learner = LearnerState(
            params=sgd.params,
            opt_state=sgd.opt_state,
            obs_stats=obs_stats,
            update_idx=k + 1,
        )
        next_carry = Carry(
            learner=learner,
            env_state=out.env_state,
            tracker=out.tracker,
            key=key_next,
            strategy_state=states or None,
        )
        return next_carry, metrics

    def _epochs(
        self,
        params: Params,
        opt_state: Params,
        obs_stats: ObsStats,
        batch: Batch,
        hp: HParams,
        key: jax.Array,
        demo_rows: DemoRows | None,
        update_idx: jax.Array,
        extras: dict[str, jax.Array],
    ) -> tuple[_SgdState, _StepRecord]:
        """``num_epochs`` shuffled passes of ``num_minibatches`` steps; records are ``[E, M]``.

        The loss strategies' terms on the demo rows are added to the PPO loss; ``extras`` (per-row data
        of the strategies, by name) are shuffled with the batch.
        """
        cfg, nets = self.config, self.networks
        policy_opt = optimizer(hp.policy_lr, hp.max_grad_norm, cfg.adam_eps)
        value_opt = optimizer(hp.value_lr, hp.max_grad_norm, cfg.adam_eps)
        added = tuple((n, s) for n, s in self._hooks if s.has_loss)

        def added_loss(p: Params, mb: Batch, mb_extras):
            # Shared by the terms: one forward pass over the demo rows, as one loss would take it.
            log_prob = nets.dist(p.policy, obs_stats, demo_rows.obs).log_prob(demo_rows.action)
            total, terms = jnp.zeros((), jnp.float32), {}
            for name, s in added:
                term, own = s.loss(
                    self, p, obs_stats, demo_rows, hp, update_idx, mb, mb_extras.get(name), log_prob
                )
                total = total + term
                terms.update(own)
            return total, terms

        grad_fn = jax.value_and_grad(ppo_loss, has_aux=True)
        added_grad_fn = jax.value_and_grad(added_loss, has_aux=True)

        def minibatch_step(state: _SgdState, xs):
            mb, mb_extras = xs
            (_, stats), grads = grad_fn(state.params, nets, obs_stats, mb, hp, cfg.clip_value)
            terms = {}
            if added:
                # The added terms' gradient is added to the finished PPO gradient: the barrier keeps XLA
                # from merging their matmuls with the PPO loss's (same weights), which would round
                # the PPO gradient differently, so that N = 0 (added gradient exactly 0) is M1 bit for bit.
                params_added, grads = jax.lax.optimization_barrier((state.params, grads))
                (_, terms), added_grads = added_grad_fn(params_added, mb, mb_extras)
                grads = jax.tree.map(jnp.add, grads, added_grads)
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
            return next_state, _StepRecord(stats, terms, grad_norm, apply, ~finite)

        def epoch(state: _SgdState, key_epoch: jax.Array):
            perm = jax.random.permutation(key_epoch, cfg.batch_size)
            shape = (cfg.num_minibatches, cfg.minibatch_size)
            minibatches = jax.tree.map(lambda x: x[perm].reshape(shape + x.shape[1:]), (batch, extras))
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
        demos: optional demonstrations for mode M2.
    """
    names = S.check_strategies(config.demo_strategies)
    if demos is not None:
        for _, strategy in S.in_order(names):
            strategy.validate(env, config, demos)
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
