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

from winjax.ppo import demo as D
from winjax.ppo.config import HParams, PPOConfig, check_hparams
from winjax.ppo.demo import DemoRows, DemoSet, ResetState, demo_slot, fill_slot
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
        demo_reset: the ``reset`` demo strategy's curriculum (None without it).
    """

    learner: LearnerState
    env_state: EnvState
    tracker: EpisodeTracker
    key: jax.Array
    demo_reset: ResetState | None = None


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
        demo_adv_mean, demo_adv_raw_mean: mean (signed) advantage of demo rows after and before
            normalisation.
        demo_log_ratio_mean, demo_log_ratio_std: of ``log π(a|s) - log μ(a|s)`` over demo rows, at the
            parameters that start the update (before any step; ``PPOConfig.demo_diagnostics``).
        demo_ratio_q10, demo_ratio_q50, demo_ratio_q90: nearest-rank quantiles of those demo ratios.
        demo_clip_frac_start: fraction of demo rows outside the clip range at the start.
        demo_grad_share: ``|∇ S_demo| / |∇ S|`` at the start of the update, where S is the clipped
            surrogate of the whole batch and S_demo its demo rows' part (policy parameters).
        dapg_loss, sil_loss: the added terms as the loss saw them (weighted; 0 when inactive).
        dapg_weight: ``λ0 λ1^k`` of this update (0 when inactive or without ``dapg``).
        sil_rows: rows the ``sil`` term saw per step (demo rows and successful agent rows).
        reset_starts: episodes started from a demo state during this rollout (``reset``).
        reset_ended, reset_successes: demo-started episodes that ended in it, and those that succeeded.
        reset_back: the curriculum's frontier, in demo steps back from the demo's end, after this update.
        reset_frontier_rate: success rate from the frontier since it last moved, after this update.
        reset_forward: updates into the curriculum's forward phase (-1: still moving back).
        reset_probability: p_k of this update.
        nonfinite_rows: rollout rows with a non-finite reward or observation (left out of training).
        nonfinite_grads: minibatch steps skipped because the gradient was not finite.
        env_nonfinite_resets: episodes the env reset because its physics went non-finite.
        nonfinite_actions: env steps of the rollout whose action had a NaN or inf entry (the env
            sanitises them, so only this count shows that the policy emits them).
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
    demo_adv_mean: jax.Array
    demo_adv_raw_mean: jax.Array
    demo_log_ratio_mean: jax.Array
    demo_log_ratio_std: jax.Array
    demo_ratio_q10: jax.Array
    demo_ratio_q50: jax.Array
    demo_ratio_q90: jax.Array
    demo_clip_frac_start: jax.Array
    demo_grad_share: jax.Array
    dapg_loss: jax.Array
    sil_loss: jax.Array
    dapg_weight: jax.Array
    sil_rows: jax.Array
    reset_starts: jax.Array
    reset_ended: jax.Array
    reset_successes: jax.Array
    reset_back: jax.Array
    reset_frontier_rate: jax.Array
    reset_forward: jax.Array
    reset_probability: jax.Array
    nonfinite_rows: jax.Array
    nonfinite_grads: jax.Array
    env_nonfinite_resets: jax.Array
    nonfinite_actions: jax.Array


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
    demo_stats: D.DemoLossStats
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


def _masked_quantile(x: jax.Array, w: jax.Array, q: float) -> jax.Array:
    """Nearest-rank quantile of the rows of positive weight (0 when there are none)."""
    n = jnp.sum((w > 0).astype(jnp.int32))
    ordered = jnp.sort(jnp.where(w > 0, x, jnp.inf))
    index = jnp.clip(jnp.round(q * (n - 1)).astype(jnp.int32), 0, x.shape[0] - 1)
    return jnp.where(n > 0, ordered[index], 0.0)


@struct.dataclass
class _DemoDiagnostics:
    log_ratio_mean: jax.Array
    log_ratio_std: jax.Array
    q10: jax.Array
    q50: jax.Array
    q90: jax.Array
    clip_frac: jax.Array
    grad_share: jax.Array

    @classmethod
    def zeros(cls) -> _DemoDiagnostics:
        z = jnp.zeros((), jnp.float32)
        return cls(z, z, z, z, z, z, z)


def _demo_diagnostics(
    networks: Networks, params: Params, obs_stats: ObsStats, batch: Batch, hp: HParams
) -> _DemoDiagnostics:
    """Demo ratios and the demo rows' share of the surrogate's gradient, at the update's start."""
    w = batch.weight
    is_demo = batch.is_demo.astype(jnp.float32)
    demo_w = w * is_demo

    def surrogate(policy, part):
        lp = networks.dist(policy, obs_stats, batch.obs).log_prob(batch.action)
        ratio = jnp.exp(lp - batch.log_prob)
        clipped = jnp.clip(ratio, 1.0 - hp.clip_eps, 1.0 + hp.clip_eps)
        s = jnp.minimum(ratio * batch.advantage, clipped * batch.advantage)
        return -jnp.sum(part * w * s) / jnp.maximum(jnp.sum(w), 1.0), lp

    parts = jnp.stack([is_demo, 1.0 - is_demo])
    grads, lp = jax.vmap(jax.grad(surrogate, has_aux=True), (None, 0))(params.policy, parts)
    g_demo = jax.tree.map(lambda g: g[0], grads)
    g_full = jax.tree.map(lambda g: g[0] + g[1], grads)
    full_norm = optax.tree.norm(g_full)
    share = optax.tree.norm(g_demo) / jnp.maximum(full_norm, 1e-30)
    log_ratio = lp[0] - batch.log_prob
    mean = _mean(log_ratio, demo_w)
    std = jnp.sqrt(_mean(jnp.square(log_ratio - mean), demo_w))
    ratio = jnp.exp(log_ratio)
    outside = (jnp.abs(ratio - 1.0) > hp.clip_eps).astype(jnp.float32)
    return _DemoDiagnostics(
        log_ratio_mean=mean,
        log_ratio_std=std,
        q10=_masked_quantile(ratio, demo_w, 0.1),
        q50=_masked_quantile(ratio, demo_w, 0.5),
        q90=_masked_quantile(ratio, demo_w, 0.9),
        clip_frac=_mean(outside, demo_w),
        grad_share=jnp.where(jnp.sum(demo_w) > 0, share, 0.0),
    )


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
        check_hparams(hp)  # where the values are concrete; traced ones pass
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
        if self.demos is not None and (self.config.bc_steps or self.config.critic_steps):
            learner = self._warm_start(learner, hp)
        reset = None
        if self.demos is not None and "reset" in self.strategies:
            reset = ResetState.zeros(self.config.num_envs)
            env_state, reset = self._first_curriculum_starts(env_state, reset, hp, key_env)
        return Carry(
            learner=learner,
            env_state=env_state,
            tracker=EpisodeTracker.zeros(self.config.num_envs),
            key=key_run,
            demo_reset=reset,
        )

    def _first_curriculum_starts(
        self, env_state: EnvState, reset: ResetState, hp: HParams, key_env: jax.Array
    ) -> tuple[EnvState, ResetState]:
        """The first episodes start at the curriculum's frontier with its probability, as later
        auto-resets do: otherwise every env would first run a whole episode of the task's own (3000
        steps on the paper's task) before the curriculum saw any. With N = 0 the probability is 0
        and the states are M1's; the keys are M1's too (a fold of the env key, not a new split)."""
        key_state, key_hook = jax.random.split(jax.random.fold_in(key_env, 1))
        start = D.demo_start_state(self.env, self.demos, hp, reset.back, key_state, self.config.num_envs)
        p = D.reset_probability(hp, jnp.zeros((), jnp.int32), reset)
        zero = jnp.zeros((), jnp.int32)
        hook = D.reset_hook(start, p)
        everyone = env_state.replace(done=jnp.ones_like(env_state.done))
        (from_demo, _, _), started = hook(
            (reset.from_demo, D.ResetStats(zero, zero, zero), key_hook), everyone
        )
        return started.replace(done=env_state.done), reset.replace(from_demo=from_demo)

    @property
    def strategies(self) -> tuple[str, ...]:
        """The demo strategies of this run (``PPOConfig.demo_strategies``)."""
        return self.config.demo_strategies

    def _warm_start(self, learner: LearnerState, hp: HParams) -> LearnerState:
        """Behaviour cloning and critic regression on the run's demo before the first update.

        The normaliser is seeded with the demo's observations, so that the warm-started networks see
        the inputs they were fitted on. Adam at ``hp.warmstart_lr`` on all valid rows, full batch.
        Applied only when ``hp.demo_updates > 0``: with N = 0 the initial learner is M1's.
        """
        cfg, nets = self.config, self.networks
        rows = self.prepare_demos(hp)
        stats = learner.obs_stats
        if cfg.normalize_obs:
            stats = update_obs_stats(stats, rows.obs, rows.weight)
        opt = _optimizer(hp.warmstart_lr, jnp.float32(jnp.inf), cfg.adam_eps)

        def fit(params, loss, steps):
            def body(carry, _):
                p, s = carry
                grads = jax.grad(loss)(p)
                upd, s = opt.update(grads, s, p)
                return (optax.apply_updates(p, upd), s), None

            (params, _), _ = jax.lax.scan(body, (params, opt.init(params)), None, length=steps)
            return params

        params = learner.params
        w = rows.weight
        if cfg.bc_steps:
            bc = lambda p: -D._masked_mean(nets.dist(p, stats, rows.obs).log_prob(rows.action), w)  # noqa: E731
            params = params.replace(policy=fit(params.policy, bc, cfg.bc_steps))
        if cfg.critic_steps:
            mse = lambda p: 0.5 * D._masked_mean(jnp.square(nets.value(p, stats, rows.obs) - rows.to_go), w)  # noqa: E731
            params = params.replace(value=fit(params.value, mse, cfg.critic_steps))
        warm = learner.replace(params=params, obs_stats=stats)
        use = hp.demo_updates > 0
        return jax.tree.map(lambda a, b: jnp.where(use, a, b), warm, learner)

    def prepare_demos(self, hp: HParams) -> DemoRows | None:
        """Rows of demo ``hp.demo_index`` with the strategies' fields (once per run); None without demos.

        A `DemoRows` (a `Batch` with what recomputing needs); slot strategies recompute per update.
        """
        if self.demos is None:
            return None
        strategy = D.slot_strategy(self.strategies)
        prepare = D.prepare_rows if strategy is None else strategy.prepare
        return prepare(self.demos, hp, self.networks)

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

        has_demos = self.demos is not None
        names = self.strategies if has_demos else ()
        if has_demos and demo_rows is None:
            raise ValueError("this run has demos: pass demo_rows=ppo.prepare_demos(hp)")
        active = learner.update_idx < hp.demo_updates
        restart, restart_carry, reset_p = None, None, jnp.zeros((), jnp.float32)
        if "reset" in names:
            with jax.named_scope("ppo/demo_reset"):
                key_reset = jax.random.fold_in(key_demo, 1)
                key_state, key_hook = jax.random.split(key_reset)
                start = D.demo_start_state(
                    self.env, self.demos, hp, carry.demo_reset.back, key_state, self.config.num_envs
                )
                reset_p = D.reset_probability(hp, learner.update_idx, carry.demo_reset)
                restart = D.reset_hook(start, reset_p)
                zero = jnp.zeros((), jnp.int32)
                restart_carry = (carry.demo_reset.from_demo, D.ResetStats(zero, zero, zero), key_hook)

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
                restart=restart,
                restart_carry=restart_carry,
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
        slot_strategy = D.slot_strategy(names)
        if has_demos:
            demo_active = active
        if slot_strategy is not None:
            with jax.named_scope("ppo/demo"):
                slot = demo_slot(
                    slot_strategy,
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
        demo_w = batch.weight * batch.is_demo.astype(jnp.float32)
        demo_abs_adv_raw = _mean(jnp.abs(batch.advantage), demo_w)
        demo_adv_raw_mean = _mean(batch.advantage, demo_w)
        if cfg.normalize_advantage:
            batch = batch.replace(advantage=normalize_advantage(batch.advantage, batch.weight))

        diagnostics = _DemoDiagnostics.zeros()
        if has_demos and cfg.demo_diagnostics and slot_strategy is not None:
            with jax.named_scope("ppo/demo_diagnostics"):
                diagnostics = _demo_diagnostics(self.networks, params, stats, batch, hp)

        success = None
        if "sil" in names and cfg.sil_agent_rows:
            ok = D.episode_success(traj.reward, traj.done, traj.truncated) & traj.finite
            success = _flatten_env_major(ok).astype(jnp.float32) * (1.0 - batch.is_demo.astype(jnp.float32))

        with jax.named_scope("ppo/sgd"):
            sgd, records = self._epochs(
                params,
                learner.opt_state,
                stats,
                batch,
                hp,
                key_sgd,
                demo_rows=demo_rows if has_demos else None,
                update_idx=learner.update_idx,
                success=success,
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
        demo_reset = carry.demo_reset
        zero_i = jnp.zeros((), jnp.int32)
        reset_stats = D.ResetStats(zero_i, zero_i, zero_i)
        if restart is not None:
            from_demo, reset_stats, _ = out.restart_carry
            last = D.last_start(self.demos, hp)
            demo_reset = D.advance_curriculum(carry.demo_reset, reset_stats, hp, active, from_demo, last)
        dst = records.demo_stats
        dapg_w = D.dapg_weight(hp, learner.update_idx) if "dapg" in names else jnp.zeros((), jnp.float32)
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
            demo_adv_mean=_mean(batch.advantage, demo_w),
            demo_adv_raw_mean=demo_adv_raw_mean,
            demo_log_ratio_mean=diagnostics.log_ratio_mean,
            demo_log_ratio_std=diagnostics.log_ratio_std,
            demo_ratio_q10=diagnostics.q10,
            demo_ratio_q50=diagnostics.q50,
            demo_ratio_q90=diagnostics.q90,
            demo_clip_frac_start=diagnostics.clip_frac,
            demo_grad_share=diagnostics.grad_share,
            dapg_loss=_mean(dst.dapg_loss, applied),
            sil_loss=_mean(dst.sil_loss, applied),
            dapg_weight=dapg_w,
            sil_rows=_mean(dst.sil_rows, applied),
            reset_starts=reset_stats.starts,
            reset_ended=reset_stats.ended,
            reset_successes=reset_stats.successes,
            reset_back=zero_i if demo_reset is None else demo_reset.back,
            reset_frontier_rate=jnp.zeros((), jnp.float32)
            if demo_reset is None
            else demo_reset.frontier_rate,
            reset_forward=jnp.full((), -1, jnp.int32) if demo_reset is None else demo_reset.forward,
            reset_probability=reset_p,
            nonfinite_rows=jnp.sum((~traj.finite).astype(jnp.int32)),
            nonfinite_grads=jnp.sum(records.nonfinite_grad.astype(jnp.int32)),
            env_nonfinite_resets=env_resets.astype(jnp.int32),
            nonfinite_actions=ep.nonfinite_actions,
        )
        learner = LearnerState(
            params=sgd.params,
            opt_state=sgd.opt_state,
            obs_stats=obs_stats,
            update_idx=learner.update_idx + 1,
        )
        next_carry = Carry(
            learner=learner,
            env_state=out.env_state,
            tracker=out.tracker,
            key=key_next,
            demo_reset=demo_reset,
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
        demo_rows: DemoRows | None = None,
        update_idx: jax.Array | None = None,
        success: jax.Array | None = None,
    ) -> tuple[_SgdState, _StepRecord]:
        """``num_epochs`` shuffled passes of ``num_minibatches`` steps; records are ``[E, M]``.

        With demos, the loss strategies' terms (`winjax.ppo.demo.demo_loss`) are added to the PPO loss;
        ``success`` (f32[R], agent rows of successful episodes) is shuffled with the batch for ``sil``.
        """
        cfg = self.config
        policy_opt = _optimizer(hp.policy_lr, hp.max_grad_norm, cfg.adam_eps)
        value_opt = _optimizer(hp.value_lr, hp.max_grad_norm, cfg.adam_eps)
        names = self.strategies if demo_rows is not None else ()
        added = any(D.STRATEGIES[n].kind == "loss" for n in names)

        def demo_loss(p: Params, mb: Batch, mb_success):
            return D.demo_loss(names, p, self.networks, obs_stats, demo_rows, hp, update_idx, mb, mb_success)

        grad_fn = jax.value_and_grad(ppo_loss, has_aux=True)
        demo_grad_fn = jax.value_and_grad(demo_loss, has_aux=True)

        def minibatch_step(state: _SgdState, xs):
            mb, mb_success = xs
            (_, stats), grads = grad_fn(state.params, self.networks, obs_stats, mb, hp, cfg.clip_value)
            if added:
                # The demo terms' gradient is added to the finished PPO gradient: the barrier keeps XLA
                # from merging their matmuls with the PPO loss's (same weights), which would round
                # the PPO gradient differently, so that N = 0 (demo gradient exactly 0) is M1 bit for bit.
                params_demo, grads = jax.lax.optimization_barrier((state.params, grads))
                (_, demo_stats), demo_grads = demo_grad_fn(params_demo, mb, mb_success)
                grads = jax.tree.map(jnp.add, grads, demo_grads)
            else:
                zero = jnp.zeros((), jnp.float32)
                demo_stats = D.DemoLossStats(zero, zero, zero)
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
            return next_state, _StepRecord(stats, demo_stats, grad_norm, apply, ~finite)

        def epoch(state: _SgdState, key_epoch: jax.Array):
            perm = jax.random.permutation(key_epoch, cfg.batch_size)
            shape = (cfg.num_minibatches, cfg.minibatch_size)
            minibatches = jax.tree.map(lambda x: x[perm].reshape(shape + x.shape[1:]), (batch, success))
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
    names = D.check_strategies(config.demo_strategies)
    if demos is not None:
        if D.slot_strategy(names) is not None and config.demo_slot == 0:
            raise ValueError("demos were given but PPOConfig.demo_slot is 0")
        if "reset" in names:
            if demos.starts is None or demos.start_mask is None:
                raise ValueError("the reset strategy needs DemoSet.starts (the demos' simulator states)")
            if not hasattr(env, "start_from"):
                raise ValueError("the reset strategy needs an env with start_from(start, key)")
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
