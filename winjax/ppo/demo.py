"""Demonstrations on device and their injection into the PPO batch (mode M2).

Injection is data, not control flow. Every update's batch has a fixed slot of ``PPOConfig.demo_slot``
rows: the tail of the env-major flattened rollout, i.e. the (last part of the) unrolls of the last
``ceil(demo_slot / unroll_length)`` environments. While ``update_idx < hp.demo_updates`` the first
``round(hp.demo_fraction * demo_slot)`` slot rows are replaced by demo rows; otherwise, and wherever the
demo has no row to give, the slot keeps the agent rows that were collected there anyway. So one compiled
program serves every N, fraction and demo index (all traced), and with N = 0 the batch is the agent's
batch, bit for bit. Replaced agent rows were still simulated: env steps per update do not depend on N,
and GAE of the kept agent rows is computed on whole unrolls.

Strategies are chosen statically by name from `STRATEGIES` (``PPOConfig.demo_strategy``) and compose:
``"recompute+dapg+reset"`` or ``("recompute", "dapg", "reset")``. There are three kinds:

- *slot* strategies (at most one) say how the slot's demo rows get log p, advantage and targets:
  ``paper`` (the stored fields, as the paper) and ``recompute`` (log p = log π_old(a|s) from the policy
  that starts the update, so the ratio is 1 at the first epoch and PPO's clip is a trust region around
  the demo action; advantages and targets by GAE with the current critic over the demo's rows in
  order); ``switch`` is either, per run (``HParams.demo_recompute``). Without a slot strategy, demo
  rows never enter the PPO batch.
- *loss* strategies add a term on the run's demo rows (all its valid rows, every minibatch step):
  ``dapg`` (``-λ0 λ1^k E_D[log π(a|s)]``, `dapg_term`) and ``sil`` (self-imitation, `sil_terms`).
- ``reset``: a fraction p_k of the training envs' auto-resets start from the demo's stored simulator
  states, an adaptive reverse-then-forward curriculum (RFCL): the frontier moves backwards from
  installation as the episodes started there succeed, and once it has reached the demo's first state
  the starts widen to the task's own (`ResetState`, `reset_hook`, `advance_curriculum`).

Every strategy acts only while ``update_idx < hp.demo_updates`` (N) and every number of it is traced
from `HParams`: one compiled program serves every N, and with N = 0 a run is M1's bit for bit. Every
strategy can also be switched off by its weights, so one program compiled for the union of several
compositions (`union_strategy`) runs each of them (`hparams_for`): strategies side by side in one
program, as seeds, demos and N are. The optional warm starts (``PPOConfig.bc_steps``,
``critic_steps``) run in `PPO.init` when N > 0.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from winjax.ppo.config import HParams
from winjax.ppo.losses import Batch, compute_gae
from winjax.ppo.networks import Networks, Params
from winjax.ppo.normalize import ObsStats
from winjax.types import EnvState

LOG_PROB_PAPER = math.log(0.75)
"""The paper's stored log-probability of every demonstrated action."""


@struct.dataclass
class DemoSet:
    """Demonstrations as padded arrays: the paper's 6-tuples (s, a, r, v, log p, s') per row.

    Rows of one demonstration are in time order, valid rows first (``mask`` is a prefix), and the last
    valid row is the terminal one. The rows may be a subsequence of the recorded steps (the paper keeps
    the key states and samples steps between them); ``value`` is whatever the converter stored (the
    paper: the discounted return-to-go of the recorded trajectory).

    Attributes:
        obs: f32[D, T, obs].
        action: f32[D, T, act]: env actions in [-1, 1].
        reward: f32[D, T].
        value: f32[D, T].
        log_prob: f32[D, T].
        next_obs: f32[D, T, obs].
        mask: bool[D, T]: valid rows.
        starts: optional pytree of ``[D, S, ...]`` arrays: the simulator state at each recorded step of
            each demo, in the form the env's ``start_from(start, key)`` takes (for the window env a
            `winjax.env.core.StartState`); needed by the ``reset`` strategy.
        start_mask: optional bool[D, S]: valid starts (a prefix per demo).
    """

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    value: jax.Array
    log_prob: jax.Array
    next_obs: jax.Array
    mask: jax.Array
    starts: Any = None
    start_mask: jax.Array | None = None

    @property
    def num_demos(self) -> int:
        return self.mask.shape[0]

    @property
    def max_length(self) -> int:
        return self.mask.shape[1]


def _terminal_rows(mask: jax.Array) -> jax.Array:
    """bool[..., T]: the last valid row of each demo, and every padding row (so nothing leaks)."""
    next_mask = jnp.concatenate([mask[..., 1:], jnp.zeros_like(mask[..., :1])], axis=-1)
    return ~mask | ~next_mask


def demo_set_from_episodes(
    obs: jax.typing.ArrayLike,
    action: jax.typing.ArrayLike,
    reward: jax.typing.ArrayLike,
    mask: jax.typing.ArrayLike,
    gamma: float = 0.99,
    next_obs: jax.typing.ArrayLike | None = None,
    log_prob: float = LOG_PROB_PAPER,
) -> DemoSet:
    """Completes (s, a, r) rows into the paper's 6-tuples.

    ``v`` is the return-to-go ``V(s) = r + γ V(s')`` over the given rows, ending at 0 after the last
    valid row; ``log p`` is the constant ``log_prob`` (the paper: ln 0.75); ``s'`` defaults to the next
    row's ``s``, and the terminal row's ``s'`` is its own ``s``, as in the paper.

    Args:
        obs: [D, T, obs]. action: [D, T, act]. reward: [D, T]. mask: bool[D, T] (a prefix per demo).
        gamma: discount of the return-to-go.
        next_obs: optional [D, T, obs].
        log_prob: stored log-probability of every action.
    """
    obs = jnp.asarray(obs, jnp.float32)
    reward = jnp.asarray(reward, jnp.float32)
    mask = jnp.asarray(mask, bool)
    reward = jnp.where(mask, reward, 0.0)
    done = _terminal_rows(mask)
    zeros = jnp.zeros_like(reward)
    # With V = 0, GAE at λ = 1 is exactly the discounted reward-to-go.
    rtg = compute_gae(reward.T, zeros.T, zeros.T, done.T, zeros.T > 0, gamma, 1.0).returns.T
    if next_obs is None:
        shifted = jnp.concatenate([obs[:, 1:], obs[:, -1:]], axis=1)
        next_obs = jnp.where(done[..., None], obs, shifted)
    return DemoSet(
        obs=obs,
        action=jnp.asarray(action, jnp.float32),
        reward=reward,
        value=jnp.where(mask, rtg, 0.0),
        log_prob=jnp.full(mask.shape, log_prob, jnp.float32),
        next_obs=jnp.asarray(next_obs, jnp.float32),
        mask=mask,
    )


@struct.dataclass
class DemoRows(Batch):
    """One demo's rows as the strategies use them: a `Batch` ``[T]`` and what recomputing needs.

    Attributes:
        reward: f32[T]: the reward of the transition from this row to ``next_obs``, i.e. the next
            row's stored reward (the demo set stores the reward of arriving at each state, as the
            paper does); 0 at the terminal row. What ``recompute``'s δ and the returns ``to_go``
            sum, so they mean what the agent's own rewards and values mean.
        next_obs: f32[T, obs].
        terminal: bool[T]: the demo's last valid row (and padding): no bootstrap after it.
        cut: bool[T]: the next row is not this row's successor (``next_obs != obs[t + 1]``), so a GAE
            trace stops here and bootstraps from V(next_obs).
        to_go: f32[T]: discounted reward-to-go along the rows at the run's γ (G of ``sil`` and the
            critic warm start).
    """

    reward: jax.Array
    next_obs: jax.Array
    terminal: jax.Array
    cut: jax.Array
    to_go: jax.Array

    def as_batch(self) -> Batch:
        return Batch(**{f.name: getattr(self, f.name) for f in dataclasses.fields(Batch)})


@dataclasses.dataclass(frozen=True)
class DemoStrategy:
    """One demonstration strategy (see the module doc for the kinds).

    Attributes:
        prepare: slot strategies: ``(demos, hp, networks) -> DemoRows[T]``, once per run: the rows of
            demo ``hp.demo_index`` with their stored advantages and targets (``weight`` = the mask).
        slot_rows: slot strategies: ``(rows, index[S], params, obs_stats, networks, hp) -> Batch[S]``,
            every update: the rows that go into the slot (a strategy may recompute fields here with
            the networks that start the update).
        kind: ``"slot"``, ``"loss"`` or ``"reset"``.
    """

    prepare: Callable[..., Batch] | None = None
    slot_rows: Callable[..., Batch] | None = None
    kind: str = "slot"


def _terminal_and_cut(demo: DemoSet) -> tuple[jax.Array, jax.Array]:
    terminal = _terminal_rows(demo.mask)
    successor = jnp.concatenate([demo.obs[1:], demo.obs[-1:]])
    cut = ~terminal & jnp.any(demo.next_obs != successor, axis=-1)
    return terminal, cut


def prepare_rows(demos: DemoSet, hp: HParams, networks: Networks) -> DemoRows:
    """The paper's buffer: stored v and log p; advantages by GAE-λ over the stored rows.

    Each demo is one path through a Spinning Up ``PPOBuffer``: ``A = GAE(r, v_stored)`` with the run's γ
    and λ, a terminal last row (value 0 after it), and value targets the discounted reward-to-go along
    the stored rows. When the rows are every recorded step and ``v`` is the return-to-go, every δ is 0,
    so demo advantages are 0 before normalisation and the demos act mostly through the value targets.
    Every strategy starts from these rows.
    """
    demo = jax.tree.map(lambda x: x[hp.demo_index], demos)
    terminal, cut = _terminal_and_cut(demo)
    done = terminal[:, None]
    value = demo.value[:, None]
    next_value = jnp.concatenate([value[1:], jnp.zeros_like(value[:1])])
    reward = demo.reward[:, None]
    not_truncated = jnp.zeros_like(done)
    valid = demo.mask[:, None]
    gae = compute_gae(reward, value, next_value, done, not_truncated, hp.gamma, hp.gae_lambda, valid)
    to_go = compute_gae(reward, value, next_value, done, not_truncated, hp.gamma, 1.0, valid)
    # The stored reward of row t is the reward of arriving at s_t (V_stored(s_t) includes it); the
    # agent's V(s_t) counts only the rewards after s_t, so recomputed advantages and the returns G
    # use the reward of leaving s_t: the next row's.
    leave = jnp.where(terminal | ~demo.mask, 0.0, jnp.concatenate([demo.reward[1:], jnp.zeros((1,))]))
    zeros = jnp.zeros_like(value)
    rtg = compute_gae(leave[:, None], zeros, zeros, done, not_truncated, hp.gamma, 1.0, valid).returns[:, 0]
    return DemoRows(
        obs=demo.obs,
        action=networks.from_env(demo.action),
        log_prob=demo.log_prob,
        value=demo.value,
        advantage=gae.advantage[:, 0],
        returns=to_go.returns[:, 0],
        weight=demo.mask.astype(jnp.float32),
        is_demo=jnp.ones_like(demo.mask),
        reward=leave,
        next_obs=demo.next_obs,
        terminal=terminal,
        cut=cut,
        to_go=jnp.where(demo.mask, rtg, 0.0),
    )


_paper_prepare = prepare_rows  # the name the paper strategy had


def _batch_of(rows: Batch) -> Batch:
    return rows.as_batch() if isinstance(rows, DemoRows) else rows


def _gather_rows(
    rows: Batch,
    index: jax.Array,
    params: Params,
    obs_stats: ObsStats,
    networks: Networks,
    hp: HParams | None = None,
) -> Batch:
    del params, obs_stats, networks, hp  # the paper keeps the stored fields
    return jax.tree.map(lambda x: x[index], _batch_of(rows))


def recompute_fields(
    rows: DemoRows, params: Params, obs_stats: ObsStats, networks: Networks, hp: HParams
) -> Batch:
    """The ``recompute`` strategy's fields of every row, from the networks that start the update.

    ``log p = log π(a|s)`` (ratio 1 at the first epoch); ``value = V(s)``; advantages by GAE-λ with
    ``δ_t = r_t + γ V(s'_t) - V(s_t)`` over the rows in order, no bootstrap after the terminal row, and
    the trace cut (bootstrapping from V(s'_t)) where the next row is not the successor; value targets
    ``A + V``.
    """
    sg = jax.lax.stop_gradient
    log_prob = sg(networks.dist(params.policy, obs_stats, rows.obs).log_prob(rows.action))
    value = sg(networks.value(params.value, obs_stats, rows.obs))
    next_value = sg(networks.value(params.value, obs_stats, rows.next_obs))
    done = rows.terminal | rows.cut
    col = lambda x: x[:, None]  # noqa: E731
    gae = compute_gae(
        col(rows.reward),
        col(value),
        col(next_value),
        col(done),
        col(rows.cut),
        hp.gamma,
        hp.gae_lambda,
        col(rows.weight > 0),
    )
    valid = rows.weight > 0
    return _batch_of(rows).replace(
        log_prob=jnp.where(valid, log_prob, 0.0),
        value=jnp.where(valid, value, 0.0),
        advantage=gae.advantage[:, 0],
        returns=jnp.where(valid, gae.returns[:, 0], 0.0),
    )


def _recompute_rows(
    rows: DemoRows, index: jax.Array, params: Params, obs_stats: ObsStats, networks: Networks, hp: HParams
) -> Batch:
    full = recompute_fields(rows, params, obs_stats, networks, hp)
    return jax.tree.map(lambda x: x[index], full)


def _switch_rows(
    rows: DemoRows, index: jax.Array, params: Params, obs_stats: ObsStats, networks: Networks, hp: HParams
) -> Batch:
    paper = _gather_rows(rows, index, params, obs_stats, networks, hp)
    recomputed = _recompute_rows(rows, index, params, obs_stats, networks, hp)
    use = hp.demo_recompute > 0
    return jax.tree.map(lambda a, b: jnp.where(use, a, b), recomputed, paper)


STRATEGIES: dict[str, DemoStrategy] = {
    "paper": DemoStrategy(prepare=prepare_rows, slot_rows=_gather_rows, kind="slot"),
    "recompute": DemoStrategy(prepare=prepare_rows, slot_rows=_recompute_rows, kind="slot"),
    # paper or recompute per run (HParams.demo_recompute): lets one program hold runs of both.
    "switch": DemoStrategy(prepare=prepare_rows, slot_rows=_switch_rows, kind="slot"),
    "dapg": DemoStrategy(kind="loss"),
    "sil": DemoStrategy(kind="loss"),
    "reset": DemoStrategy(kind="reset"),
}


def check_strategies(names: tuple[str, ...]) -> tuple[str, ...]:
    """Validates a composition of strategy names; returns it. At most one slot strategy, no repeats."""
    unknown = [n for n in names if n not in STRATEGIES]
    if unknown:
        raise ValueError(f"unknown demo strategy {unknown[0]!r}; choose from {sorted(STRATEGIES)}")
    if len(set(names)) != len(names):
        raise ValueError(f"demo strategy named twice in {names}")
    slots = [n for n in names if STRATEGIES[n].kind == "slot"]
    if len(slots) > 1:
        raise ValueError(f"at most one slot strategy (paper or recompute), got {slots}")
    return names


def slot_strategy(names: tuple[str, ...]) -> DemoStrategy | None:
    """The composition's slot strategy, or None."""
    slots = [STRATEGIES[n] for n in names if STRATEGIES[n].kind == "slot"]
    return slots[0] if slots else None


def union_strategy(compositions: Sequence[tuple[str, ...]]) -> tuple[str, ...]:
    """One composition that can run every one of ``compositions``, each as its runs' `HParams`
    (`hparams_for`) switch off what that composition lacks: one compiled program for all of them.

    The added strategies are united; the slot is ``paper`` or ``recompute`` if that is the only one
    named, and ``switch`` if both are.
    """
    names: list[str] = []
    for comp in compositions:
        for n in check_strategies(tuple(comp)):
            if n not in names:
                names.append(n)
    slots = [n for n in names if STRATEGIES[n].kind == "slot"]
    if len(slots) > 1:
        names = ["switch"] + [n for n in names if n not in slots]
    return check_strategies(tuple(names))


def hparams_for(hp: HParams, own: tuple[str, ...], union: tuple[str, ...]) -> HParams:
    """``hp`` for a run of composition ``own`` inside a program compiled for ``union``
    (`union_strategy`): every strategy of the union that ``own`` lacks is switched off by its weight
    (no demo rows in the slot, λ0 = 0, no self-imitation, no demo starts), and ``switch`` picks
    ``own``'s slot. The run then computes what a program of ``own`` alone computes."""
    own, union = check_strategies(tuple(own)), check_strategies(tuple(union))
    own_slot = [n for n in own if STRATEGIES[n].kind == "slot"]
    union_slot = [n for n in union if STRATEGIES[n].kind == "slot"]
    fits = all(n in union for n in own if STRATEGIES[n].kind != "slot") and (
        not own_slot or own_slot == union_slot or union_slot == ["switch"]
    )
    if not fits:
        raise ValueError(f"a program of strategies {union} cannot run {own}: build it with union_strategy")
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    changes = {"demo_recompute": jnp.asarray(int(own_slot == ["recompute"]), jnp.int32)}
    if union_slot and not own_slot:
        changes["demo_fraction"] = f32(0.0)
    if "dapg" in union and "dapg" not in own:
        changes["dapg_lambda0"] = f32(0.0)
    if "sil" in union and "sil" not in own:
        changes["sil_coef"] = f32(0.0)
    if "reset" in union and "reset" not in own:
        changes["reset_fraction"] = f32(0.0)
    return hp.replace(**changes)


# --- added loss terms ------------------------------------------------------------------------------


def _masked_mean(x: jax.Array, w: jax.Array) -> jax.Array:
    return jnp.sum(w * x) / jnp.maximum(jnp.sum(w), 1.0)


def dapg_weight(hp: HParams, update_idx: jax.Array) -> jax.Array:
    """``λ0 · λ1^k`` while ``k < N``, else 0."""
    k = update_idx.astype(jnp.float32)
    weight = hp.dapg_lambda0 * jnp.power(hp.dapg_lambda1, k)
    return jnp.where(update_idx < hp.demo_updates, weight, 0.0)


def dapg_term(log_prob: jax.Array, weight: jax.Array, coef: jax.Array) -> jax.Array:
    """DAPG's demo term ``-coef · mean_D[log π(a|s)]`` over the rows of nonzero ``weight``."""
    return -coef * _masked_mean(log_prob, weight)


def sil_terms(
    log_prob: jax.Array, value: jax.Array, returns: jax.Array, weight: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Self-imitation (Oh et al. 2018): ``(E[-log π(a|s) (G - V)+], E[((G - V)+)^2] / 2)``.

    The clipped advantage is a constant for the policy term (no gradient into the critic from it);
    the value term trains the critic towards G where G beats V. Means are over rows of nonzero weight.
    """
    adv = jnp.maximum(returns - value, 0.0)
    policy = _masked_mean(-log_prob * jax.lax.stop_gradient(adv), weight)
    value_term = 0.5 * _masked_mean(jnp.square(adv), weight)
    return policy, value_term


@struct.dataclass
class DemoLossStats:
    """Added demo loss terms of one minibatch step (already weighted; 0 when inactive)."""

    dapg_loss: jax.Array
    sil_loss: jax.Array
    sil_rows: jax.Array


def demo_loss(
    names: tuple[str, ...],
    params: Params,
    networks: Networks,
    obs_stats: ObsStats,
    rows: DemoRows | None,
    hp: HParams,
    update_idx: jax.Array,
    agent: Batch | None = None,
    agent_success: jax.Array | None = None,
) -> tuple[jax.Array, DemoLossStats]:
    """The added loss terms of the loss strategies in ``names`` (0 where none is selected or inactive).

    Args:
        names: the composition.
        params, networks, obs_stats: current networks.
        rows: `DemoRows` of the run's demo.
        hp: hyperparameters.
        update_idx: k.
        agent: the minibatch (for ``sil`` on the agent's successful rows), with ``agent_success``
            f32[R] marking its rows whose episode ended in a success.
    """
    zero = jnp.zeros((), jnp.float32)
    if rows is None or not any(STRATEGIES[n].kind == "loss" for n in names):
        return zero, DemoLossStats(zero, zero, zero)
    active = update_idx < hp.demo_updates
    w = rows.weight
    log_prob = networks.dist(params.policy, obs_stats, rows.obs).log_prob(rows.action)
    total, dapg, sil, sil_rows = zero, zero, zero, zero
    if "dapg" in names:
        dapg = dapg_term(log_prob, w, dapg_weight(hp, update_idx))
        total = total + dapg
    if "sil" in names:
        value = networks.value(params.value, obs_stats, rows.obs)
        lp, v, g, sw = log_prob, value, rows.to_go, w
        if agent is not None and agent_success is not None:
            agent_lp = networks.dist(params.policy, obs_stats, agent.obs).log_prob(agent.action)
            agent_v = networks.value(params.value, obs_stats, agent.obs)
            lp = jnp.concatenate([lp, agent_lp])
            v = jnp.concatenate([v, agent_v])
            g = jnp.concatenate([g, agent.returns])
            sw = jnp.concatenate([sw, agent_success * agent.weight])
        policy_term, value_term = sil_terms(lp, v, g, sw)
        sil = jnp.where(active, hp.sil_coef * (policy_term + hp.sil_value_coef * value_term), 0.0)
        sil_rows = jnp.where(active, jnp.sum(sw), 0.0)
        total = total + sil
    return total, DemoLossStats(dapg_loss=dapg, sil_loss=sil, sil_rows=sil_rows)


def episode_success(reward: jax.Array, done: jax.Array, truncated: jax.Array) -> jax.Array:
    """bool[T, B]: the row's episode ends within the unroll in a success (a termination with positive
    reward: the window task's installation; its collision reward is negative)."""
    success = done & ~truncated & (reward > 0)

    def backward(nxt, row):
        s, d = row
        out = jnp.where(d, s, nxt)
        return out, out

    _, out = jax.lax.scan(backward, jnp.zeros_like(done[0]), (success, done), reverse=True)
    return out


# --- reset: episodes from demo states (a reverse curriculum) ---------------------------------------


@struct.dataclass
class ResetState:
    """The ``reset`` strategy's part of the carry: an adaptive reverse-then-forward curriculum.

    Episodes start at a frontier state of the run's demonstration, ``back`` demo steps before its end.
    The frontier moves back once the episodes started from it succeed often enough; once it has
    reached the demo's first state and succeeds from there, the start distribution widens to the
    task's own over ``reset_forward`` updates (the forward phase), as in RFCL (Tao et al. 2024).

    Attributes:
        back: i32[]: demo steps back from the demo's last start; the frontier's index is
            ``max(L - 1 - back, 0)`` for a demo of L starts.
        from_demo: bool[B]: env b's current episode started from a demo state.
        ended: i32[]: demo-started episodes that ended since the frontier last moved.
        successes: i32[]: those of them that succeeded.
        forward: i32[]: updates into the forward phase (-1: still moving back).
    """

    back: jax.Array
    from_demo: jax.Array
    ended: jax.Array
    successes: jax.Array
    forward: jax.Array

    @classmethod
    def zeros(cls, num_envs: int) -> ResetState:
        zero = jnp.zeros((), jnp.int32)
        return cls(
            back=zero,
            from_demo=jnp.zeros((num_envs,), bool),
            ended=zero,
            successes=zero,
            forward=jnp.full((), -1, jnp.int32),
        )

    @property
    def frontier_rate(self) -> jax.Array:
        """f32[]: success rate from the frontier since it last moved (0 before any episode ended)."""
        return self.successes.astype(jnp.float32) / jnp.maximum(self.ended, 1).astype(jnp.float32)


@struct.dataclass
class ResetStats:
    """Counts of one rollout: demo starts made, demo-started episodes that ended, and their successes."""

    starts: jax.Array
    ended: jax.Array
    successes: jax.Array


def reset_probability(hp: HParams, update_idx: jax.Array, state: ResetState) -> jax.Array:
    """p_k, the chance that an auto-reset starts at the curriculum instead of the task's own start.

    ``reset_fraction`` while the frontier moves back; in the forward phase it falls linearly to 0
    over ``reset_forward`` updates; 0 once ``k >= N``.
    """
    p0 = jnp.clip(hp.reset_fraction, 0.0, 1.0)
    span = jnp.maximum(hp.reset_forward, 1).astype(jnp.float32)
    fading = jnp.clip(1.0 - state.forward.astype(jnp.float32) / span, 0.0, 1.0)
    p = jnp.where(state.forward < 0, p0, p0 * fading)
    return jnp.where(update_idx < hp.demo_updates, p, 0.0)


def last_start(demos: DemoSet, hp: HParams) -> jax.Array:
    """i32[]: the index of demo ``hp.demo_index``'s last start state (0 for an empty demo)."""
    return jnp.maximum(jnp.sum(demos.start_mask[hp.demo_index].astype(jnp.int32)) - 1, 0)


def reset_start_index(demos: DemoSet, hp: HParams, back: jax.Array) -> jax.Array:
    """i32[]: the start state of demo ``hp.demo_index`` that ``back`` steps back from its end is."""
    last = last_start(demos, hp)
    return jnp.clip(last - back, 0, last)


def demo_start_indices(
    demos: DemoSet, hp: HParams, back: jax.Array, key: jax.Array, num_envs: int
) -> jax.Array:
    """i32[num_envs]: the demo steps episodes start from: each ``U{0..reset_window}`` demo steps after
    the frontier (clipped to the demo's last start)."""
    offsets = jax.random.randint(key, (num_envs,), 0, jnp.maximum(hp.reset_window, 0) + 1)
    return jnp.minimum(reset_start_index(demos, hp, back) + offsets, last_start(demos, hp))


def demo_start_state(
    env, demos: DemoSet, hp: HParams, back: jax.Array, key: jax.Array, num_envs: int
) -> EnvState:
    """One first `EnvState` per env (leading axis ``[num_envs]``) of episodes started from the
    curriculum's demo states (`demo_start_indices`).

    With ``hp.reset_horizon > 0`` such an episode is truncated (and bootstrapped) after
    ``reset_horizon`` steps more than the demo took from its start state: an episode from near the
    end of a demo is short, so the envs come back to the frontier often even when the task's own
    episodes are long (the paper's 3000 steps)."""
    key_index, key_env = jax.random.split(key)
    indices = demo_start_indices(demos, hp, back, key_index, num_envs)
    starts = jax.tree.map(lambda x: x[hp.demo_index][indices], demos.starts)
    state = jax.vmap(env.start_from)(starts, jax.random.split(key_env, num_envs))
    # Envs without a step limit of their own (the probes) keep their episodes as they are.
    max_steps = getattr(getattr(env, "config", None), "max_steps", None)
    if max_steps is None:
        return state
    horizon = jnp.minimum(hp.reset_horizon + (last_start(demos, hp) - indices), max_steps)
    step = jnp.where(hp.reset_horizon > 0, max_steps - horizon, state.step).astype(state.step.dtype)
    return state.replace(step=step)


def reset_hook(start: EnvState, p: jax.Array):
    """The rollout's restart hook: each auto-reset becomes ``start`` with probability ``p``.

    ``start`` is one state for every env, or one per env (a leading ``[B]`` axis).

    Returns ``hook(carry, next_state[B]) -> (carry, next_state[B])`` with ``carry = (from_demo[B],
    ResetStats, key)``. A demo start keeps the step's reward, done, truncated, terminal_obs, key and
    nonfinite (they describe the finished episode and the env's own random stream) and takes the
    physics, observation, episode step and task flags of ``start``.
    """

    def hook(carry, nxt: EnvState):
        from_demo, stats, key = carry
        key, key_pick = jax.random.split(key)
        done = nxt.done
        chosen = done & jax.random.bernoulli(key_pick, p, done.shape)
        success = done & ~nxt.truncated & (nxt.reward > 0)
        ended = done & from_demo

        def pick(fresh, old):
            if old.ndim == 0 or old.shape[0] != chosen.shape[0]:
                # Not per env: MJX Warp shares some buffers (contacts, empty fields) across worlds.
                return old
            mask = chosen.reshape(chosen.shape + (1,) * (old.ndim - 1))
            fresh = fresh if fresh.ndim == old.ndim else fresh[None]
            return jnp.where(mask, fresh.astype(old.dtype), old)

        replaced = jax.tree.map(
            pick,
            (start.physics, start.obs, start.step, start.task),
            (
                nxt.physics,
                nxt.obs,
                nxt.step,
                nxt.task,
            ),
        )
        physics, obs, step, task = replaced
        nxt = nxt.replace(physics=physics, obs=obs, step=step, task=task)
        stats = ResetStats(
            starts=stats.starts + jnp.sum(chosen.astype(jnp.int32)),
            ended=stats.ended + jnp.sum(ended.astype(jnp.int32)),
            successes=stats.successes + jnp.sum((ended & success).astype(jnp.int32)),
        )
        from_demo = jnp.where(done, chosen, from_demo)
        return (from_demo, stats, key), nxt

    return hook


def advance_curriculum(
    state: ResetState,
    stats: ResetStats,
    hp: HParams,
    active: jax.Array,
    from_demo: jax.Array,
    last: jax.Array,
) -> ResetState:
    """One update of the curriculum (only while ``active``).

    The rollout's demo-started episodes that ended add to the frontier's counts. Once at least
    ``reset_min_episodes`` have ended there and their success rate is at least ``reset_threshold``,
    the frontier moves ``reset_step`` demo steps back and its counts start again, or, if it already
    stood at the demo's first state (``back >= last``), the forward phase begins. In the forward
    phase ``forward`` counts updates.
    """
    ended = state.ended + stats.ended
    successes = state.successes + stats.successes
    rate = successes.astype(jnp.float32) / jnp.maximum(ended, 1).astype(jnp.float32)
    reverse = state.forward < 0
    passed = (
        active & reverse & (ended >= jnp.maximum(hp.reset_min_episodes, 1)) & (rate >= hp.reset_threshold)
    )
    at_start = state.back >= last
    move = passed & ~at_start
    begin_forward = passed & at_start
    forward = jnp.where(begin_forward, 0, jnp.where(~reverse & active, state.forward + 1, state.forward))
    return ResetState(
        back=state.back + jnp.where(move, hp.reset_step, 0),
        from_demo=from_demo,
        ended=jnp.where(passed, 0, ended),
        successes=jnp.where(passed, 0, successes),
        forward=forward.astype(jnp.int32),
    )


def sample_slot(
    key: jax.Array, valid: jax.Array, slot: int, n_active: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Chooses demo rows for the slot: distinct valid rows in random order.

    If the demo has at most ``n_active`` valid rows, all of them go in (the paper: the whole demo sits
    in the buffer); otherwise a uniform random subset of ``n_active`` rows, drawn anew each update.

    Args:
        key: PRNG key.
        valid: bool[T]: the demo's valid rows.
        slot: static slot size S.
        n_active: i32[]: how many leading slot positions may take a demo row.

    Returns:
        ``(index, take)``: i32[S] row indices into the demo, and bool[S] whether position i takes it.
    """
    length = valid.shape[0]
    scores = jnp.where(valid, jax.random.uniform(key, (length,)), -1.0)
    k = min(slot, length)
    _, index = jax.lax.top_k(scores, k)
    position = jnp.arange(slot)
    if k < slot:
        index = jnp.concatenate([index, jnp.zeros((slot - k,), index.dtype)])
    take = (position < k) & valid[index] & (position < n_active)
    return index, take


@struct.dataclass
class DemoSlot:
    """The demo rows offered to one update's slot and where they are taken.

    Attributes:
        rows: `Batch` [S].
        take: bool[S]: slot position i holds ``rows[i]`` (else the agent row collected there).
    """

    rows: Batch
    take: jax.Array


def demo_slot(
    strategy: DemoStrategy,
    prepared: Batch,
    key: jax.Array,
    hp: HParams,
    update_idx: jax.Array,
    slot: int,
    params: Params,
    obs_stats: ObsStats,
    networks: Networks,
) -> DemoSlot:
    """Demo rows for update ``update_idx``: active while ``update_idx < hp.demo_updates``."""
    active = update_idx < hp.demo_updates
    n_active = jnp.round(hp.demo_fraction * slot).astype(jnp.int32)
    index, take = sample_slot(key, prepared.weight > 0, slot, n_active)
    rows = strategy.slot_rows(prepared, index, params, obs_stats, networks, hp)
    return DemoSlot(rows=rows, take=take & active)


def fill_slot(agent: Batch, slot: DemoSlot) -> Batch:
    """Puts the taken demo rows into the last S rows of the agent batch ``[R]``."""
    size = slot.take.shape[0]
    keep = agent.weight.shape[0] - size

    def mix(agent_x, demo_x):
        take = slot.take.reshape(slot.take.shape + (1,) * (agent_x.ndim - 1))
        tail = jnp.where(take, demo_x.astype(agent_x.dtype), agent_x[keep:])
        return jnp.concatenate([agent_x[:keep], tail])

    return jax.tree.map(mix, agent, slot.rows)
