"""Demonstration strategies beyond the paper: worked examples of each term, composition, the reset
strategy's start states, N = 0 == M1 bit for bit and one program for every N (tiny shared programs)."""

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from winjax.checks import Rule, hparam
from winjax.ppo import HParams, PPOConfig, demo_set_from_episodes, make_ppo, stack_hparams
from winjax.ppo import probes as P
from winjax.ppo import strategies as D
from winjax.ppo.demo import prepare_rows
from winjax.ppo.hparams import hparam_rules
from winjax.ppo.losses import masked_mean
from winjax.ppo.networks import ActionDist, Params
from winjax.ppo.strategies.slot import masked_quantile

# --- worked examples of the terms ------------------------------------------------------------------


def test_dapg_term_and_weight():
    log_prob = jnp.array([-1.0, -2.0, -4.0])
    weight = jnp.array([1.0, 1.0, 0.0])
    hp = HParams.create(demo_updates=5, dapg_lambda0=0.01, dapg_lambda1=0.95)
    w2 = D.dapg_weight(hp, jnp.int32(2))
    np.testing.assert_allclose(w2, 0.01 * 0.95**2, rtol=1e-6)
    assert float(D.dapg_weight(hp, jnp.int32(5))) == 0.0  # k >= N: off
    # -λ0 λ1^2 · mean(-1, -2) = 0.009025 * 1.5
    np.testing.assert_allclose(D.dapg_term(log_prob, weight, w2), 0.0135375, rtol=1e-6)
    grad = jax.grad(lambda lp: D.dapg_term(lp, weight, w2))(log_prob)
    np.testing.assert_allclose(grad, [-0.0045125, -0.0045125, 0.0], rtol=1e-6)


def test_sil_terms_worked_example():
    log_prob = jnp.array([-1.0, -2.0, -3.0])
    value = jnp.array([1.0, 3.0, 0.0])
    returns = jnp.array([2.0, 2.0, 1.0])
    weight = jnp.array([1.0, 1.0, 0.0])
    # (G - V)+ = (1, 0, [1, padding]); policy term mean(1·1, 2·0) = 0.5; value term 0.5·mean(1, 0).
    policy, value_term = D.sil_terms(log_prob, value, returns, weight)
    np.testing.assert_allclose([policy, value_term], [0.5, 0.25], rtol=1e-6)
    g_lp = jax.grad(lambda lp: D.sil_terms(lp, value, returns, weight)[0])(log_prob)
    np.testing.assert_allclose(g_lp, [-0.5, 0.0, 0.0], rtol=1e-6)
    # The policy term sends nothing into the critic; the value term pulls V up where G beats it.
    g_v_policy = jax.grad(lambda v: D.sil_terms(log_prob, v, returns, weight)[0])(value)
    np.testing.assert_array_equal(g_v_policy, 0.0)
    g_v = jax.grad(lambda v: D.sil_terms(log_prob, v, returns, weight)[1])(value)
    np.testing.assert_allclose(g_v, [-0.5, 0.0, 0.0], rtol=1e-6)


@dataclasses.dataclass(frozen=True)
class _StubNetworks:
    """V(s) = s[0]; the policy is N(0, 1) per dimension everywhere."""

    def dist(self, params, stats, obs):
        zeros = jnp.zeros(obs.shape[:-1] + (1,))
        return ActionDist(mean=zeros, log_std=zeros)

    def value(self, params, stats, obs):
        return obs[..., 0]

    def from_env(self, action):
        return action


_NO_PARAMS = Params(policy={}, value={})


def _hook_carry(from_demo, key, held=None, slots=None, from_task=None):
    """The carry `D.reset_hook` starts from: per-env flags (bool lists) and fresh counts; ``held`` and
    ``from_task`` default to all False."""
    n = len(from_demo)
    flags = lambda x: jnp.zeros(n, bool) if x is None else jnp.array(x, bool)  # noqa: E731
    return (flags(from_demo), D.ResetStats.zeros(), jax.random.key(key), flags(held), slots, flags(from_task))


def _three_rows(next_first=2.0):
    obs = np.array([[[1.0], [2.0], [3.0]]], np.float32)
    demos = demo_set_from_episodes(
        obs, np.array([[[0.0], [1.0], [2.0]]]), [[0.5, 0.0, 1.0]], np.ones((1, 3), bool)
    )
    nxt = np.array([[[next_first], [3.0], [3.0]]], np.float32)
    return demos.replace(next_obs=jnp.asarray(nxt))


def test_recompute_fields_worked_example():
    hp = HParams.create(gamma=0.9, gae_lambda=0.5)
    nets = _StubNetworks()
    rows = prepare_rows(_three_rows(), hp, nets)
    out = D.recompute_fields(rows, _NO_PARAMS, None, nets, hp)
    # Stored rewards are on arrival (0.5, 0, 1); leaving a row earns the next row's: r = (0, 1, 0).
    # V = (1, 2, 3), V(s') = (2, 3, -); δ = (0 + 1.8 - 1, 1 + 2.7 - 2, 0 - 3) = (0.8, 1.7, -3)
    # A = (0.8 + 0.45 (1.7 + 0.45·(-3)), 1.7 + 0.45·(-3), -3) = (0.9575, 0.35, -3); targets A + V.
    np.testing.assert_allclose(rows.reward, [0.0, 1.0, 0.0])
    np.testing.assert_allclose(out.advantage, [0.9575, 0.35, -3.0], rtol=1e-6)
    np.testing.assert_allclose(out.returns, [1.9575, 2.35, 0.0], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(out.value, [1.0, 2.0, 3.0])
    # log π_old(a|s) of N(0, 1): the ratio is 1 at the first epoch.
    lp = -0.5 * np.array([0.0, 1.0, 4.0]) - 0.5 * math.log(2 * math.pi)
    np.testing.assert_allclose(out.log_prob, lp, rtol=1e-6)


def test_recompute_cuts_the_trace_where_rows_are_not_successors():
    hp = HParams.create(gamma=0.9, gae_lambda=0.5)
    nets = _StubNetworks()
    rows = prepare_rows(_three_rows(next_first=5.0), hp, nets)
    np.testing.assert_array_equal(rows.cut, [True, False, False])
    out = D.recompute_fields(rows, _NO_PARAMS, None, nets, hp)
    # Row 0 bootstraps from V(s'_0) = 5 and takes nothing from row 1's trace: A_0 = 0 + 4.5 - 1.
    np.testing.assert_allclose(out.advantage, [3.5, 0.35, -3.0], rtol=1e-6)


def test_masked_quantiles_nearest_rank():
    x = jnp.array([5.0, 1.0, 3.0, 100.0])
    w = jnp.array([1.0, 1.0, 1.0, 0.0])
    got = [float(masked_quantile(x, w, q)) for q in (0.1, 0.5, 0.9)]
    assert got == [1.0, 3.0, 5.0]
    assert float(masked_quantile(x, jnp.zeros(4), 0.5)) == 0.0


def test_reset_schedule_and_curriculum():
    hp = HParams.create(
        demo_updates=4, reset_fraction=0.5, reset_threshold=0.5, reset_step=3, reset_forward=2
    )
    state = D.ResetState.zeros(2)
    # While the frontier moves back p is reset_fraction; in the forward phase it falls to 0.
    p = [float(D.reset_probability(hp, jnp.int32(k), state)) for k in (0, 2, 4, 9)]
    np.testing.assert_allclose(p, [0.5, 0.5, 0.0, 0.0])
    fwd = [
        float(D.reset_probability(hp, jnp.int32(0), state.replace(forward=jnp.int32(f))))
        for f in (0, 1, 2, 5)
    ]
    np.testing.assert_allclose(fwd, [0.5, 0.25, 0.0, 0.0])
    assert float(D.reset_probability(hp.replace(demo_updates=jnp.int32(0)), jnp.int32(0), state)) == 0.0
    demos = _three_rows().replace(start_mask=jnp.array([[True] * 6]), starts=jnp.zeros((1, 6)))
    idx = [int(D.reset_start_index(demos, hp, jnp.int32(b))) for b in (0, 2, 10)]
    assert idx == [5, 3, 0]
    on = jnp.ones((), bool)
    flags = jnp.zeros(2, bool)
    last = jnp.int32(5)

    def advance(s, ended, successes, active=on, h=hp):
        return D.advance_curriculum(
            s,
            D.ResetStats.zeros().replace(
                starts=jnp.int32(ended), ended=jnp.int32(ended), successes=jnp.int32(successes)
            ),
            h,
            active,
            flags,
            last,
        )

    moved, kept, off = advance(state, 4, 2), advance(state, 4, 1), advance(state, 4, 4, ~on)
    assert (int(moved.back), int(kept.back), int(off.back)) == (3, 0, 0)
    assert (int(moved.ended), int(kept.ended), int(kept.successes)) == (0, 4, 1)  # counts restart on a move
    # Counts add up across updates until enough episodes have ended at the frontier.
    patient = hp.replace(reset_min_episodes=jnp.int32(6))
    once = advance(state, 4, 4, h=patient)
    twice = advance(once, 4, 2, h=patient)
    assert (int(once.back), int(twice.back), int(twice.ended)) == (0, 3, 0)
    # At the demo's first state a pass starts the forward phase instead of moving further back.
    at_start = state.replace(back=jnp.int32(6))
    fwd0 = advance(at_start, 4, 4)
    fwd1 = advance(fwd0, 0, 0)
    assert (int(fwd0.back), int(fwd0.forward), int(fwd1.forward)) == (6, 0, 1)
    assert int(advance(at_start, 4, 1).forward) == -1
    # Without a memory a long stall weighs as much as what the policy does now: 0.2 from 20 updates,
    # then 0.8 from 10, stays below the threshold; with one the old failures fade and it moves.
    stalled = state.replace(ended=jnp.float32(100.0), successes=jnp.float32(20.0))
    for h, moves in ((hp, False), (hp.replace(reset_memory=jnp.int32(5)), True)):
        s = stalled
        for _ in range(10):
            s = advance(s, 5, 4, h=h)
            if int(s.back) > 0:
                break
        assert (int(s.back) > 0) is moves
    # A memory of 1 forgets all but the last update; the counts still add up within it.
    one = advance(stalled, 4, 2, h=hp.replace(reset_memory=jnp.int32(1)))
    assert int(one.back) == 3


def test_the_forward_phase_widens_only_while_the_tasks_own_starts_succeed():
    """``reset_forward_threshold``: in the forward phase ``forward`` counts an update only while the
    task's own episodes succeed at that rate (or too few have ended to judge); off, it always counts."""
    hp = HParams.create(demo_updates=100, reset_min_episodes=4, reset_forward=10, reset_forward_threshold=0.5)
    state = D.ResetState.zeros(2).replace(back=jnp.int32(6), forward=jnp.int32(3))
    on, flags, last = jnp.ones((), bool), jnp.zeros(2, bool), jnp.int32(5)

    def advance(s, ended, successes, h=hp):
        stats = D.ResetStats.zeros().replace(task_ended=jnp.int32(ended), task_successes=jnp.int32(successes))
        return D.advance_curriculum(s, stats, h, on, flags, last)

    assert int(advance(state, 2, 0).forward) == 4  # too few to judge: it widens
    held = advance(state, 8, 2)
    assert int(held.forward) == 3 and float(held.task_ended) == 8.0  # 0.25 < 0.5: it holds
    assert int(advance(held, 8, 8).forward) == 4  # 10 of 16 pass 0.5
    assert int(advance(state, 8, 2, h=hp.replace(reset_forward_threshold=jnp.float32(0.0))).forward) == 4
    # The reverse phase's task episodes do not count once the forward phase begins.
    begun = D.advance_curriculum(
        state.replace(forward=jnp.int32(-1), task_ended=jnp.float32(50.0)),
        D.ResetStats.zeros().replace(ended=jnp.int32(4), successes=jnp.int32(4)),
        hp,
        on,
        flags,
        last,
    )
    assert (int(begun.forward), float(begun.task_ended)) == (0, 0.0)
    # Once the curriculum stops (k >= N) its counts stand rather than fade.
    counted = state.replace(ended=jnp.float32(10.0), successes=jnp.float32(5.0), task_ended=jnp.float32(8.0))
    faded = hp.replace(reset_memory=jnp.int32(5))
    stopped = D.advance_curriculum(counted, D.ResetStats.zeros(), faded, ~on, flags, last)
    assert (float(stopped.frontier_rate), float(stopped.task_ended)) == (0.5, 8.0)
    assert float(D.advance_curriculum(counted, D.ResetStats.zeros(), faded, on, flags, last).ended) == 8.0


def test_the_widened_forward_phase_grows_the_starts_width_while_they_succeed():
    """``reset_widen``: in the forward phase p stays at p_0 while the width of the demo starts grows
    over ``reset_forward`` updates, each one only while the episodes from those starts (the frontier's
    counts) succeed at ``reset_forward_threshold``; at width 1 the curriculum ends (p = 0)."""
    hp = HParams.create(
        demo_updates=100, reset_fraction=0.8, reset_min_episodes=4, reset_forward=4, reset_widen=1
    )
    gated = hp.replace(reset_forward_threshold=jnp.float32(0.5))
    reverse = D.ResetState.zeros(2).replace(back=jnp.int32(6))
    widths = [float(D.start_width(hp, reverse.replace(forward=jnp.int32(f)))) for f in (-1, 0, 1, 2, 4, 9)]
    np.testing.assert_allclose(widths, [0.0, 0.0, 0.25, 0.5, 1.0, 1.0])
    p = [
        float(D.reset_probability(hp, jnp.int32(0), reverse.replace(forward=jnp.int32(f))))
        for f in (-1, 0, 3, 4)
    ]
    np.testing.assert_allclose(p, [0.8, 0.8, 0.8, 0.0])
    # Without it the width is 0 throughout, and p falls as before.
    assert (
        float(D.start_width(hp.replace(reset_widen=jnp.int32(0)), reverse.replace(forward=jnp.int32(2))))
        == 0.0
    )
    on, flags, last = jnp.ones((), bool), jnp.zeros(2, bool), jnp.int32(5)
    state = reverse.replace(forward=jnp.int32(1))

    def advance(s, ended, successes, task=(0, 0), h=gated):
        stats = D.ResetStats.zeros().replace(
            ended=jnp.int32(ended),
            successes=jnp.int32(successes),
            task_ended=jnp.int32(task[0]),
            task_successes=jnp.int32(task[1]),
        )
        return D.advance_curriculum(s, stats, h, on, flags, last)

    held = advance(state, 8, 2, task=(8, 8))  # the task's own starts do not open this gate
    assert (int(held.forward), int(held.back), float(held.ended)) == (1, 6, 8.0)
    assert int(advance(held, 8, 8).forward) == 2  # 10 of 16 pass 0.5
    assert int(advance(state, 2, 0).forward) == 2  # too few to judge: it widens
    assert int(advance(state, 8, 2, h=hp).forward) == 2  # no gate: it widens every update


def test_reset_starts_spread_over_the_window():
    demos = _three_rows().replace(start_mask=jnp.array([[True] * 6]), starts=jnp.arange(6.0)[None])

    def starts(window, back):
        hp = HParams.create(reset_window=window)
        got = D.demo_start_indices(demos, hp, jnp.int32(back), jax.random.key(0), num_envs=64)
        return set(np.asarray(got).astype(int).tolist())

    assert starts(2, 2) == {3, 4, 5}  # start index 3, up to two steps later
    assert starts(0, 2) == {3}
    assert starts(2, 0) == {5}  # clipped to the demo's last start
    assert starts(1, 10) == {0, 1}


def test_a_window_wider_than_the_rest_of_the_demo_spreads_its_starts_evenly():
    """Starts from a window past the demo's end are uniform over the steps left, not piled on the last
    state; where the window fits, the draws are those of the unclipped window, key for key."""
    demos = _three_rows().replace(start_mask=jnp.array([[True] * 6]), starts=jnp.arange(6.0)[None])
    key = jax.random.key(3)

    def draw(window, back, n=4000):
        hp = HParams.create(reset_window=window)
        return np.asarray(D.demo_start_indices(demos, hp, jnp.int32(back), key, num_envs=n)).astype(int)

    counts = np.bincount(draw(10000, 3), minlength=6)
    assert counts[:2].sum() == 0 and counts[2:].min() > 800  # 4 steps left: about 1000 each
    fits = draw(2, 5)
    np.testing.assert_array_equal(fits, np.asarray(jax.random.randint(key, (4000,), 0, 3)))


def test_frontier_by_motion_skips_where_nothing_moves():
    """With ``reset_by_motion`` the frontier steps along the demo's motion: a stretch where the person
    holds still is crossed in one move."""
    from winjax.demos.preprocess import motion_progress

    # 10 states: moving 0 -> 3, still 3 -> 7, moving 7 -> 9 (one unit a step where it moves).
    x = np.array([0, 1, 2, 3, 3, 3, 3, 3, 4, 5], np.float32)
    progress = motion_progress(np.concatenate([x[:, None], np.zeros((10, 9), np.float32)], axis=1))
    np.testing.assert_allclose(progress, x * 9 / 5, rtol=1e-6)
    demos = _three_rows().replace(
        start_mask=jnp.ones((1, 10), bool),
        starts=jnp.arange(10.0)[None],
        start_progress=jnp.asarray(progress)[None],
    )
    steps, motion = HParams.create(), HParams.create(reset_by_motion=1)
    by_steps = [int(D.reset_start_index(demos, steps, jnp.int32(b))) for b in (0, 2, 4, 9)]
    by_motion = [int(D.reset_start_index(demos, motion, jnp.int32(b))) for b in (0, 2, 4, 9)]
    assert by_steps == [9, 7, 5, 0]
    assert by_motion == [9, 8, 3, 0]  # 4 units back skips the still states 4-7 in one move
    assert motion_progress(np.zeros((4, 10))).tolist() == [0, 1, 2, 3]  # nothing moves: steps


@struct.dataclass
class _Started:
    step: jax.Array
    start: jax.Array


def test_demo_started_episodes_get_the_paced_horizon():
    """A demo start ``r`` demo steps before the demo's end is given ``reset_horizon + floor(pace * r)``
    steps (at most the env's own ``max_steps``): its step counter starts that far before the limit."""
    from types import SimpleNamespace

    demos = _three_rows().replace(start_mask=jnp.array([[True] * 6]), starts=jnp.arange(6.0)[None])
    env = SimpleNamespace(
        config=SimpleNamespace(max_steps=50),
        start_from=lambda start, key: _Started(step=jnp.zeros((), jnp.int32), start=start),
    )

    def steps_left(**hp):
        hp = HParams.create(reset_window=5, **hp)
        state = D.demo_start_state(env, demos, hp, jnp.int32(5), jax.random.key(0), 64)
        left = 50 - np.asarray(state.step)
        return {int(5 - i): int(k) for i, k in zip(np.asarray(state.start), left, strict=True)}

    assert steps_left(reset_horizon=10) == {r: 10 + r for r in range(6)}  # pace 1: the demo's own time
    assert steps_left(reset_horizon=10, reset_pace=0.5) == {r: 10 + r // 2 for r in range(6)}
    assert steps_left(reset_horizon=48) == {r: min(48 + r, 50) for r in range(6)}  # capped at max_steps
    assert set(steps_left(reset_horizon=0).values()) == {50}  # 0: the env's own episodes


def test_episode_success_marks_rows_of_successful_episodes():
    # One env: an episode ending in +1 at t=1, one truncated at t=3, one still running at t=4.
    reward = jnp.array([[0.0], [1.0], [0.0], [1.0], [0.0]])
    done = jnp.array([[0], [1], [0], [1], [0]], bool)
    truncated = jnp.array([[0], [0], [0], [1], [0]], bool)
    got = D.episode_success(reward, done, truncated)[:, 0]
    np.testing.assert_array_equal(got, [1, 1, 0, 0, 0])


def test_reset_hook_replaces_only_chosen_auto_resets():
    bank = P.ProbeBank((P.ConstantRewardProbe(),))
    states = jax.vmap(bank.reset)(jax.random.split(jax.random.key(0), 3))
    nxt = states.replace(done=jnp.array([True, False, True]), reward=jnp.array([1.0, 0.0, -1.0]))
    start = bank.start_from(
        P.ProbeStart(obs=jnp.array([7.0]), context=jnp.float32(1), step=jnp.int32(2)), None
    )
    carry = _hook_carry([True, True, False], 1, from_task=[False, False, True])
    (from_demo, stats, _, held, _, from_task), out = D.reset_hook(start, jnp.float32(1.0))(carry, nxt)
    np.testing.assert_array_equal(out.obs[:, 0], [7.0, 1.0, 7.0])
    np.testing.assert_array_equal(out.step, [2, 0, 2])
    np.testing.assert_array_equal(out.reward, nxt.reward)  # the finished episode's step is kept
    np.testing.assert_array_equal(from_demo, [True, True, True])
    # Env 0's demo-started episode ended in a success; env 2's episode was not demo-started.
    assert (int(stats.starts), int(stats.ended), int(stats.successes)) == (2, 1, 1)
    assert (int(stats.collisions), int(stats.timeouts)) == (0, 0)
    # A probe has no pickup flag: only the installed episode counts as having picked up.
    assert int(stats.picked) == 1 and not np.any(held)
    # Env 2's episode, from the task's own start, ended in a collision; every end restarts at the demo.
    assert (int(stats.task_ended), int(stats.task_successes)) == (1, 0)
    np.testing.assert_array_equal(from_task, [False, False, False])  # env 1 goes on as it was
    # With every episode demo-started, env 2's ends in a collision (terminated at a penalty), or, cut
    # at its horizon, in a timeout.
    everyone = (jnp.ones(3, bool), *carry[1:])
    (_, collided, *_), _ = D.reset_hook(start, jnp.float32(1.0))(everyone, nxt)
    (_, cut, *_), _ = D.reset_hook(start, jnp.float32(1.0))(
        everyone, nxt.replace(truncated=jnp.array([False, False, True]))
    )
    assert [int(x) for x in (collided.ended, collided.successes, collided.collisions, collided.timeouts)] == [
        2,
        1,
        1,
        0,
    ]
    assert [int(x) for x in (cut.ended, cut.successes, cut.collisions, cut.timeouts)] == [2, 1, 0, 1]
    _, same = D.reset_hook(start, jnp.float32(0.0))(carry, nxt)
    for a, b in zip(_leaves(same), _leaves(nxt), strict=True):
        np.testing.assert_array_equal(a, b)
    # Starts the frontier is not judged by still start episodes, but those episodes do not count.
    (judged_from_demo, *_), judged_out = D.reset_hook(
        start, jnp.float32(1.0), jnp.array([True, True, False])
    )(carry, nxt)
    np.testing.assert_array_equal(judged_out.obs[:, 0], [7.0, 1.0, 7.0])
    np.testing.assert_array_equal(judged_from_demo, [True, True, False])


def test_task_starts_get_their_horizon_only_while_the_curriculum_restarts_episodes():
    """``reset_task_horizon``: the auto-resets the curriculum does not take begin that many steps before
    the env's limit while p_k > 0; at p_k = 0 (M1, or after the forward phase) and at 0 they begin at 0."""
    from types import SimpleNamespace

    env = SimpleNamespace(config=SimpleNamespace(max_steps=50))
    at = lambda p, **hp: int(D.task_start_step(env, HParams.create(**hp), jnp.float32(p)))  # noqa: E731
    assert at(0.5, reset_task_horizon=10) == 40 and at(1e-3, reset_task_horizon=80) == 0
    assert at(0.0, reset_task_horizon=10) == 0 and at(0.5) == 0
    assert D.task_start_step(SimpleNamespace(), HParams.create(), jnp.float32(1.0)) is None  # the probes

    bank = P.ProbeBank((P.ConstantRewardProbe(),))
    states = jax.vmap(bank.reset)(jax.random.split(jax.random.key(0), 4))
    nxt = states.replace(done=jnp.array([True, False, True, True]), step=jnp.array([0, 7, 0, 0]))
    start = bank.start_from(
        P.ProbeStart(obs=jnp.array([7.0]), context=jnp.float32(1), step=jnp.int32(2)), None
    )
    carry = _hook_carry([False] * 4, 3, from_task=[True] * 4)
    (_, stats, *_), out = D.reset_hook(start, jnp.float32(0.5), task_step=jnp.int32(40))(carry, nxt)
    chosen = np.asarray(out.obs[:, 0]) == 7.0
    assert 0 < int(stats.starts) == chosen.sum() < 3  # this key takes some of the three, not all
    np.testing.assert_array_equal(out.step, np.where(chosen, 2, np.where(np.asarray(nxt.done), 40, 7)))


def test_demo_starts_draw_the_target_as_the_task_does(window):
    """``reset_target_range``: the demo starts' targets move within the task's ranges, nothing else does;
    at 0 the starts are the demonstration's, bit for bit."""
    env, _, demo_set = window
    ids, cfg = env.scene.ids, env.config
    fixed, _ = D.demo_starts(env, demo_set, HParams.create(), jnp.int32(3), jax.random.key(0), 16)
    moved, _ = D.demo_starts(
        env, demo_set, HParams.create(reset_target_range=1.0), jnp.int32(3), jax.random.key(0), 16
    )
    index = D.demo_start_indices(
        demo_set, HParams.create(), jnp.int32(3), jax.random.split(jax.random.key(0))[0], 16
    )
    stored = jax.tree.map(lambda x: x[0][index], demo_set.starts)
    np.testing.assert_array_equal(fixed.physics.mocap_pos, stored.mocap_pos)
    np.testing.assert_array_equal(moved.physics.qpos, fixed.physics.qpos)
    shift = np.asarray(moved.physics.mocap_pos - fixed.physics.mocap_pos)
    assert np.abs(shift[:, ids.target_mocap]).max() <= cfg.target_xyz_range + 1e-6
    assert len({tuple(np.round(r, 6)) for r in shift[:, ids.target_mocap]}) == 16
    np.testing.assert_array_equal(np.delete(shift, ids.target_mocap, axis=1), 0.0)
    np.testing.assert_array_equal(moved.obs[:, 14:17], moved.physics.mocap_pos[:, ids.target_mocap])


def test_widened_demo_starts_are_the_tasks_own_at_width_1(window):
    """``reset_widen``'s width 1 turns every demo start that does not hold the window into a draw of
    the task's own start (joint angles within the task's noise of its default); held ones stay."""
    env, _, demo_set = window
    ids, c = env.scene.ids, env.consts
    hp, key = HParams.create(reset_window=10000), jax.random.key(0)
    stored, _ = D.demo_starts(env, demo_set, hp, jnp.int32(10000), key, 32)
    wide, _ = D.demo_starts(env, demo_set, hp, jnp.int32(10000), key, 32, jnp.float32(1.0))
    held = np.asarray(stored.physics.eq_active)[:, list(ids.weld_eqs)].any(axis=1)
    assert 0 < held.sum() < 32  # the starts span the whole demonstration: some before the pickup
    arm = np.asarray(ids.arm_qpos)
    q0, q1 = np.asarray(stored.physics.qpos)[:, arm], np.asarray(wide.physics.qpos)[:, arm]
    np.testing.assert_array_equal(q1[held], q0[held])
    off = np.abs(q1[~held] - np.asarray(c.start_qpos))
    assert off.max() <= env.config.joint_noise + 1e-6 and np.abs(q1[~held] - q0[~held]).max() > 1e-3
    np.testing.assert_array_equal(np.asarray(wide.physics.qvel)[~held], 0.0)


def test_reset_hook_counts_the_ended_episodes_that_had_picked_up():
    from flax import struct

    @struct.dataclass
    class Task:
        picked_reward_given: jax.Array

    @struct.dataclass
    class State:
        physics: jax.Array
        obs: jax.Array
        step: jax.Array
        task: Task
        done: jax.Array
        truncated: jax.Array
        reward: jax.Array

    def state(done, picked, truncated=(False,) * 3):
        return State(
            physics=jnp.zeros((3, 2)),
            obs=jnp.zeros((3, 1)),
            step=jnp.zeros(3, jnp.int32),
            task=Task(jnp.array(picked)),
            done=jnp.array(done),
            truncated=jnp.array(truncated),
            reward=jnp.where(jnp.array(done) & ~jnp.array(truncated), -1.0, -1 / 3000),
        )

    hook = D.reset_hook(state((False,) * 3, (False,) * 3), jnp.float32(0.0))
    carry = _hook_carry([True] * 3, 0)
    # Env 0 picks the window up; then envs 0 and 1 time out, and the auto-reset clears their flags.
    carry, _ = hook(carry, state((False,) * 3, (True, False, False)))
    np.testing.assert_array_equal(carry[3], [True, False, False])
    carry, _ = hook(carry, state((True, True, False), (False,) * 3, truncated=(True, True, False)))
    stats = carry[1]
    assert [int(x) for x in (stats.ended, stats.timeouts, stats.picked)] == [2, 2, 1]
    np.testing.assert_array_equal(carry[3], [False, False, False])


def test_the_frontier_is_judged_by_the_starts_near_it():
    from types import SimpleNamespace

    demos = _three_rows().replace(start_mask=jnp.array([[True] * 10]), starts=jnp.arange(10.0)[None])
    env = SimpleNamespace(start_from=lambda start, key: _Started(step=jnp.zeros((), jnp.int32), start=start))

    def judged(**hp):
        hp = HParams.create(**{"reset_window": 9, **hp})
        state, mask = D.demo_starts(env, demos, hp, jnp.int32(6), jax.random.key(0), 256)
        idx = np.asarray(state.start).astype(int)
        return set(idx[np.asarray(mask)].tolist()), set(idx.tolist())

    assert judged() == (set(range(3, 10)), set(range(3, 10)))  # frontier at 3: every start counts
    assert judged(reset_judge_window=2) == ({3, 4, 5}, set(range(3, 10)))
    # Replayed starts spread over the frontier to the last start and are never judged; at 0, none.
    frontier_only, spread = judged(reset_window=0), judged(reset_window=0, reset_replay=1.0)
    assert frontier_only == ({3}, {3}) and spread == (set(), set(range(3, 10)))
    half, all_half = judged(reset_window=0, reset_replay=0.5)
    assert half == {3} and all_half == set(range(3, 10))
    # The state alone is what demo_start_state gives, from the same key.
    alone = D.demo_start_state(
        env, demos, HParams.create(reset_window=9), jnp.int32(6), jax.random.key(0), 256
    )
    both, _ = D.demo_starts(env, demos, HParams.create(reset_window=9), jnp.int32(6), jax.random.key(0), 256)
    np.testing.assert_array_equal(alone.start, both.start)


# --- composition -----------------------------------------------------------------------------------


def test_strategy_composition_parsing_and_checks():
    assert PPOConfig(demo_strategy="recompute+dapg").demo_strategies == ("recompute", "dapg")
    assert PPOConfig(demo_strategy=("sil", "reset")).demo_strategies == ("sil", "reset")
    assert PPOConfig(demo_strategy=["dapg"]).demo_strategy == ("dapg",)  # hashable
    with pytest.raises(ValueError, match="at most one slot"):
        D.check_strategies(("paper", "recompute"))
    with pytest.raises(ValueError, match="unknown"):
        D.check_strategies(("bogus",))
    with pytest.raises(ValueError, match="twice"):
        D.check_strategies(("dapg", "dapg"))
    bank = P.ProbeBank((P.ConstantRewardProbe(),))
    cfg = dataclasses.replace(CONFIG, demo_strategy="reset")
    with pytest.raises(ValueError, match="starts"):
        make_ppo(bank, cfg, _demos().replace(starts=None, start_mask=None))
    # Added strategies need no slot.
    make_ppo(bank, dataclasses.replace(CONFIG, demo_strategy="dapg", demo_slot=0), _demos())


# --- programs: one per strategy, two lanes (N = 0 and N = 3), shared -------------------------------

CONFIG = PPOConfig(
    num_envs=4,
    unroll_length=4,
    num_minibatches=2,
    num_epochs=2,
    num_updates=5,
    policy_hidden=(8,),
    value_hidden=(8,),
    demo_slot=4,
    bc_steps=2,
    critic_steps=2,
    sil_agent_rows=True,
)
N_ACTIVE = 3
HP = HParams.create(gamma=0.9, policy_lr=3e-3, value_lr=1e-2, reset_threshold=0.0, reset_step=1)
STRATEGY_NAMES = ["paper", "recompute", "dapg", "sil", "reset", "recompute+dapg+sil+reset"]


def _bank():
    return P.ProbeBank((P.ActionRewardProbe(target=0.5),))


@functools.cache
def _demos():
    rng = np.random.default_rng(0)
    t = 6
    mask = np.arange(t)[None] < np.array([6, 3])[:, None]
    demos = demo_set_from_episodes(
        rng.normal(size=(2, t, 1)),
        rng.uniform(-0.9, 0.9, (2, t, 1)),
        rng.normal(size=(2, t)),
        mask,
        gamma=0.9,
    )
    starts = P.ProbeStart(
        obs=jnp.ones((2, t, 1)), context=jnp.zeros((2, t)), step=jnp.zeros((2, t), jnp.int32)
    )
    return demos.replace(starts=starts, start_mask=demos.mask)


def _lanes():
    keys = jax.random.split(jax.random.key(3), 2)
    hp = stack_hparams([HP, HP.replace(demo_updates=jnp.int32(N_ACTIVE))])
    return keys, hp


@functools.cache
def _program(strategy):
    if strategy is None:
        ppo = make_ppo(_bank(), CONFIG)
    else:
        ppo = make_ppo(_bank(), dataclasses.replace(CONFIG, demo_strategy=strategy), _demos())
    return jax.jit(jax.vmap(ppo.train))


@functools.cache
def _result(strategy):
    return jax.block_until_ready(_program(strategy)(*_lanes()))


def _leaves(tree):
    return [
        np.asarray(jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else x)
        for x in jax.tree.leaves(tree)
    ]


@pytest.mark.parametrize("strategy", STRATEGY_NAMES)
def test_n0_is_m1_bit_for_bit(strategy):
    m1 = jax.tree.map(lambda x: x[0], _result(None))
    m2 = jax.tree.map(lambda x: x[0], _result(strategy))
    m2 = dataclasses.replace(m2, carry=m2.carry.replace(strategy_state=None))
    a, b = _leaves(m1), _leaves(m2)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("strategy", STRATEGY_NAMES)
def test_one_program_for_every_n(strategy):
    result = _result(strategy)
    fn = _program(strategy)
    keys, hp = _lanes()
    fn(keys, hp.replace(demo_updates=jnp.array([1, 4], jnp.int32), demo_index=jnp.array([1, 0], jnp.int32)))
    assert fn._cache_size() == 1
    # The active lane differs from M1 while its demos act.
    m1 = _result(None)
    assert not np.array_equal(
        result.metrics["ppo/policy_loss"][1], m1.metrics["ppo/policy_loss"][1]
    ) or not np.array_equal(result.metrics["ppo/value_loss"][1], m1.metrics["ppo/value_loss"][1])


def test_recompute_ratio_is_one_at_the_start():
    m = _result("recompute").metrics
    np.testing.assert_allclose(m["demo/ratio_q10"][1, :N_ACTIVE], 1.0, rtol=1e-5)
    np.testing.assert_allclose(m["demo/ratio_q90"][1, :N_ACTIVE], 1.0, rtol=1e-5)
    np.testing.assert_allclose(m["demo/log_ratio_mean"][1, :N_ACTIVE], 0.0, atol=1e-5)
    assert np.all(m["demo/clip_frac_start"][1, :N_ACTIVE] == 0)


def test_paper_diagnostics_recorded():
    m = _result("paper").metrics
    active = slice(0, N_ACTIVE)
    q10, q50, q90 = (np.asarray(m[f"demo/ratio_q{q}"])[1, active] for q in (10, 50, 90))
    assert np.all((0 < q10) & (q10 <= q50) & (q50 <= q90))
    assert np.all(np.asarray(m["demo/log_ratio_std"])[1, active] > 0)
    share = np.asarray(m["demo/grad_share"])[1]
    assert np.all(np.isfinite(share)) and np.all(share >= 0) and np.all(share[N_ACTIVE:] == 0)
    # Here the paper's demo ratios sit below 1 - ε and their advantages are negative, so the clip
    # removes the demo rows' whole policy gradient; recomputed log p (ratio 1) keeps it.
    assert np.all(np.asarray(m["demo/clip_frac_start"])[1, active] == 1)
    recomputed = np.asarray(_result("recompute").metrics["demo/grad_share"])[1]
    assert np.all(recomputed[active] > 0)
    # Raw advantages of the paper's dense demos are 0 (δ = 0), normalised ones -mean/std of the batch.
    np.testing.assert_allclose(m["demo/adv_raw_mean"][1, active], 0.0, atol=1e-5)
    assert np.all(np.asarray(m["demo/adv_mean"])[1, active] != 0)
    for name in ("demo/ratio_q50", "demo/grad_share", "demo/adv_mean", "demo/log_ratio_mean"):
        assert np.all(np.asarray(m[name])[0] == 0), name


def test_added_terms_active_for_n_updates():
    m = _result("recompute+dapg+sil+reset").metrics
    k = np.arange(CONFIG.num_updates)
    np.testing.assert_allclose(m["dapg/weight"][1], np.where(k < N_ACTIVE, 0.01 * 0.95**k, 0.0), rtol=1e-6)
    assert np.all(np.asarray(m["dapg/loss"])[1, :N_ACTIVE] != 0) and np.all(
        np.asarray(m["dapg/loss"])[1, N_ACTIVE:] == 0
    )
    assert np.all(np.asarray(m["sil/rows"])[1, :N_ACTIVE] >= 6)  # the demo's rows, at least
    assert np.all(np.asarray(m["sil/loss"])[1, N_ACTIVE:] == 0)
    for name in ("dapg/loss", "sil/loss", "dapg/weight", "reset/starts", "reset/frontier"):
        assert np.all(np.asarray(m[name])[0] == 0), name


def test_reset_strategy_starts_episodes_from_demo_states():
    m = _result("reset").metrics
    p = np.asarray(m["reset/probability"])[1]
    # The frontier is still moving back while the demos are on (three moves cross this demo), so p
    # stays at reset_fraction; after N it is 0.
    np.testing.assert_allclose(p[:N_ACTIVE], 0.5, rtol=1e-6)
    assert np.all(p[N_ACTIVE:] == 0)
    starts = np.asarray(m["reset/starts"])[1]
    assert starts[0] > 0 and np.all(starts[N_ACTIVE:] == 0)
    # One-step episodes with positive reward succeed: with threshold 0 the start moves back once per
    # update in which demo-started episodes ended, and stays once the demos are off.
    back = np.asarray(m["reset/frontier"])[1]
    assert back[N_ACTIVE - 1] >= 1 and np.all(back[N_ACTIVE:] == back[N_ACTIVE - 1])
    assert np.all(np.diff(back) >= 0)


def test_union_strategy_and_switches():
    comps = [("paper",), ("recompute",), ("recompute", "dapg"), ("paper", "sil"), ("paper", "reset")]
    union = D.union_strategy(comps)
    assert union == ("switch", "dapg", "sil", "reset")
    assert D.union_strategy([("paper",), ("paper", "sil")]) == ("paper", "sil")
    hp = HParams.create(demo_updates=20)
    dapg = D.hparams_for(hp, ("recompute", "dapg"), union)
    assert int(dapg.demo_recompute) == 1 and float(dapg.dapg_lambda0) == float(hp.dapg_lambda0)
    assert float(dapg.sil_coef) == 0 and float(dapg.reset_fraction) == 0 and float(dapg.demo_fraction) == 1
    reset = D.hparams_for(hp, ("reset",), union)  # no slot strategy of its own: an empty slot
    assert float(reset.demo_fraction) == 0 and float(reset.reset_fraction) == float(hp.reset_fraction)
    assert int(reset.demo_recompute) == 0 and float(reset.dapg_lambda0) == 0
    with pytest.raises(ValueError, match="cannot run"):
        D.hparams_for(hp, ("recompute",), ("paper", "sil"))
    with pytest.raises(ValueError, match="cannot run"):
        D.hparams_for(hp, ("paper", "dapg"), ("paper", "sil"))


UNION_RUNS = ["paper", "recompute", "dapg", "sil", "reset"]


def test_one_program_runs_every_strategy():
    """The union program's runs, switched by their `HParams`, are the single-strategy programs' runs."""
    union = D.union_strategy([tuple(n.split("+")) for n in UNION_RUNS])
    keys, hp = _lanes()
    run_hp = jax.tree.map(lambda x: x[1], hp)  # the lane with N = 3
    hps = stack_hparams([D.hparams_for(run_hp, (n,), union) for n in UNION_RUNS])
    fn = _program("+".join(union))
    got = jax.block_until_ready(fn(jnp.stack([keys[1]] * len(UNION_RUNS)), hps))
    for i, name in enumerate(UNION_RUNS):
        want = _result(name)
        for a, b in zip(_leaves(want.carry.learner.params), _leaves(got.carry.learner.params), strict=True):
            np.testing.assert_allclose(b[i], a[1], rtol=1e-5, atol=1e-6, err_msg=name)
        for field in (
            "ppo/policy_loss",
            "ppo/value_loss",
            "train/episode_return",
            "dapg/loss",
            "sil/loss",
            "reset/starts",
        ):
            np.testing.assert_allclose(
                got.metrics[field][i],
                want.metrics[field][1],
                rtol=1e-5,
                atol=1e-6,
                err_msg=f"{name} {field}",
            )
    assert fn._cache_size() == 1


def test_warm_starts_fit_the_demo():
    cfg = dataclasses.replace(CONFIG, demo_strategy="dapg", bc_steps=50, critic_steps=50)
    ppo = make_ppo(_bank(), cfg, _demos())
    init = jax.jit(jax.vmap(ppo.init))
    keys, hp = _lanes()
    hp = hp.replace(warmstart_lr=jnp.full((2,), 1e-2))
    carry = init(keys, hp)
    rows = ppo.prepare_demos(HP)
    lanes = [jax.tree.map(lambda x, i=i: x[i], carry.learner) for i in range(2)]
    log_lik = [float(masked_mean(ppo.dist(lr, rows.obs).log_prob(rows.action), rows.weight)) for lr in lanes]
    err = [float(masked_mean(jnp.square(ppo.value(lr, rows.obs) - rows.to_go), rows.weight)) for lr in lanes]
    assert log_lik[1] > log_lik[0] + 0.1 and err[1] < 0.5 * err[0]
    # N = 0: the plain initial learner.
    plain = jax.vmap(make_ppo(_bank(), CONFIG).init)(keys, hp)
    for x, y in zip(_leaves(plain.learner), _leaves(jax.tree.map(lambda x: x, carry.learner)), strict=True):
        np.testing.assert_array_equal(x[0], y[0])


# --- a new strategy: one class (and its numbers) and one registry line -------------------------------


@struct.dataclass
class _ToyHParams:
    increment: jax.Array = hparam(1, Rule(integer=True, low=0, high=100), "added per active update.")


class _CountActiveUpdates(D.Strategy):
    """A toy strategy: counts the updates in which the demos act, in its own part of the carry, by its own
    number ``hp.toy.increment``."""

    hparams = _ToyHParams
    metrics = {"toy/active_updates": np.int32(0)}

    def init(self, ppo, env_state, hp, key):
        return env_state, jnp.zeros((), jnp.int32)

    def finish(self, ppo, state, restart_carry, hp, update_idx):
        state = state + (update_idx < hp.demo.updates).astype(jnp.int32) * hp.toy.increment
        return state, {"toy/active_updates": state}


def test_a_new_strategy_is_one_class_and_one_registry_line(monkeypatch):
    monkeypatch.setitem(D.STRATEGIES, "toy", _CountActiveUpdates())
    # Its numbers are settings like any other: a default, a rule, a flat name, a sweep axis.
    assert hparam_rules()["toy_increment"] == Rule(integer=True, low=0, high=100)
    assert int(HParams.create().toy.increment) == 1
    with pytest.raises(ValueError, match=r"^HParams\.toy_increment must be an integer in \[0, 100\]"):
        HParams.create(toy_increment=101)
    cfg = dataclasses.replace(CONFIG, demo_strategy="toy", num_updates=4, bc_steps=0, critic_steps=0)
    out = jax.jit(make_ppo(_bank(), cfg, _demos()).train)(
        jax.random.key(0), HP.replace(demo_updates=2, toy_increment=3)
    )
    np.testing.assert_array_equal(out.metrics["toy/active_updates"], [3, 6, 6, 6])
    assert int(out.carry.strategy_state["toy"]) == 6
    assert out.metrics["demo/rows"].shape == (4,)  # PPO's own metrics as always
    monkeypatch.undo()
    assert "toy_increment" not in hparam_rules() and "toy" not in HParams.create().strategies


# --- the window env: demo start states are valid simulator states ----------------------------------


@pytest.fixture(scope="module")
def window():
    from winjax.demos.bundled import bundled_env_config, load_bundled
    from winjax.demos.preprocess import to_demo_set
    from winjax.env import make_env

    env = make_env(bundled_env_config())
    demos = load_bundled(env).select([0])
    demo_set, _ = to_demo_set(demos, env.consts.max_delta, 16, env=env)
    return env, demos, demo_set


def test_window_demo_starts_are_valid_states(window):
    from winjax.env import core

    env, demos, demo_set = window
    ep = demos.episode(0)
    n, pickup = len(ep["actions"]), int(ep["key_states"][1])
    assert demo_set.start_mask.shape == (1, n) and bool(np.all(demo_set.start_mask))
    start_from = jax.jit(env.start_from)
    step = jax.jit(lambda s, a: core.step(env, s, a))
    weld = np.array(env.scene.ids.weld_eqs)
    for t in (0, pickup - 1, pickup, pickup + 300, n - 1):
        start = jax.tree.map(lambda x, t=t: x[0, t], demo_set.starts)
        state = start_from(start, jax.random.key(0))
        held = t >= pickup
        assert bool(state.task.grasped) == held and bool(state.task.picked_reward_given) == held
        assert int(np.sum(np.asarray(start.eq_active)[weld])) == int(held)
        np.testing.assert_array_equal(state.obs[:14], ep["qpos"][t])  # arm and window pose as stored
        # The demo's own actions from there replay the demo (C MuJoCo) and stay finite.
        for k in range(min(3, n - t)):
            state = step(state, ep["actions"][t + k])
            ref = ep["qpos"][t + k + 1] if t + k + 1 < n else ep["final_qpos"]
            np.testing.assert_allclose(state.physics.qpos, ref, atol=1e-4)
            assert bool(np.all(np.isfinite(np.asarray(state.physics.qvel))))
        ee = state.physics.sensordata[env.scene.ids.sensor_ee_pos : env.scene.ids.sensor_ee_pos + 3]
        grasp_gap = float(np.linalg.norm(core._grasp_point(env, state.physics) - ee))
        if held:  # the weld holds the window's grasp point at the tool
            assert grasp_gap < env.config.pickup_threshold
    assert bool(state.task.installed)  # the last start installs at once with the demo's last action


# --- the curriculum on a probe with a known answer --------------------------------------------------


@functools.cache
def _chain_run():
    chain = P.ChainProbe()
    xs = np.linspace(0.0, 1.0, 11, dtype=np.float32)[None, :, None]  # a demo walking 0 -> 1
    demos = demo_set_from_episodes(xs, np.ones_like(xs), np.zeros((1, 11)), np.ones((1, 11), bool))
    demos = demos.replace(starts=jnp.asarray(xs[..., 0]), start_mask=jnp.ones((1, 11), bool))
    cfg = PPOConfig(
        num_envs=16,
        unroll_length=16,
        num_minibatches=2,
        num_epochs=4,
        num_updates=80,
        policy_hidden=(16,),
        value_hidden=(16,),
        demo_slot=0,
        demo_strategy="reset",
    )
    hp = HParams.create(
        policy_lr=3e-3,
        value_lr=3e-3,
        gamma=0.95,
        demo_updates=80,
        reset_fraction=1.0,
        reset_threshold=0.6,
        reset_min_episodes=8,
        reset_step=2,
        reset_forward=6,
    )
    ppo = make_ppo(chain, cfg, demos)
    return ppo, hp, jax.block_until_ready(jax.jit(ppo.train)(jax.random.key(0), hp))


def test_curriculum_frontier_moves_only_past_the_threshold_and_reaches_the_task_start():
    ppo, hp, out = _chain_run()
    m = out.metrics
    back, forward = np.asarray(m["reset/frontier"]), np.asarray(m["reset/forward"])
    ended, successes = np.asarray(m["reset/ended"]), np.asarray(m["reset/successes"])
    threshold, least = float(hp.reset_threshold), int(hp.reset_min_episodes)
    # Replay the counts: the frontier moves (or the forward phase begins) exactly at the updates
    # where the episodes ended at it since its last move reach the threshold.
    count, wins, before, moves = 0, 0, 0, 0
    for k in range(len(back)):
        count, wins = count + ended[k], wins + successes[k]
        passed = forward[k - 1] < 0 if k else True
        passed = passed and count >= least and wins / max(count, 1) >= threshold
        moved = back[k] > before or (forward[k] == 0 and (k == 0 or forward[k - 1] < 0))
        assert moved == passed, f"update {k}: moved {moved}, passed {passed} ({wins}/{count})"
        if passed:
            count, wins, moves = 0, 0, moves + 1
        before = back[k]
    assert np.all(np.diff(back) >= 0) and moves >= 6
    # It walked back to the demo's first state (x = 0, the task's own start), then widened the
    # starts to the task's own: p falls to 0 over reset_forward updates.
    assert back[-1] >= 10 and forward[-1] >= int(hp.reset_forward)
    p = np.asarray(m["reset/probability"])
    assert p[0] == 1.0 and p[-1] == 0.0
    # And the policy it leaves solves the task from its own start: push right all the way.
    action = ppo.act(out.carry.learner, jnp.linspace(0.0, 0.9, 10)[:, None])
    assert np.all(np.asarray(action) > 0.5)


@struct.dataclass
class _Held:
    picked_reward_given: jax.Array


def _held_states(obs, held, done, step, reward=None):
    n = len(obs)
    z = jnp.zeros(n)
    return P.EnvState(
        physics=jnp.asarray(obs, jnp.float32),
        obs=jnp.asarray(obs, jnp.float32)[:, None],
        reward=z if reward is None else jnp.asarray(reward, jnp.float32),
        done=jnp.asarray(done, bool),
        truncated=jnp.zeros(n, bool),
        terminal_obs=jnp.asarray(obs, jnp.float32)[:, None],
        step=jnp.asarray(step, jnp.int32),
        task=_Held(jnp.asarray(held, bool)),
        key=jax.random.split(jax.random.key(0), n),
        nonfinite=jnp.zeros(n, jnp.int32),
    )


class _StoredX:
    """An env whose start form is its state's x, held from the start (the kept pickups' form)."""

    def start_from(self, x, key):
        one = _held_states(jnp.reshape(x, (1,)), [True], [False], [0])
        return jax.tree.map(lambda leaf: leaf[0], one.replace(key=key[None]))


def test_reset_keeps_the_agents_own_pickups_and_starts_there():
    """The hook keeps an env's state where its episode picked the window up (not a step that ended an
    episode, nor a start that began holding it), and `own_starts` starts episodes only at kept ones,
    with the step they had; those starts do not count towards the frontier."""
    n = 4
    slots = D.OwnStarts(
        start=jnp.zeros(n), step=jnp.zeros(n, jnp.int32), valid=jnp.zeros(n, bool), active=jnp.zeros(n, bool)
    )
    frontier = _held_states([9.0] * n, [False] * n, [False] * n, [0] * n)
    keep = lambda s: s.physics  # noqa: E731  (the start form of these states: their physics)
    hook = D.reset_hook(frontier, jnp.float32(0.0), None, None, keep)
    carry = _hook_carry([False] * n, 1, held=[False, False, True, False], slots=slots)
    # env 0 picks up within its episode; env 1 picks up on a step that ends it; env 2 already held;
    # env 3 does not pick up.
    nxt = _held_states(
        [1.0, 2.0, 3.0, 4.0], [True, True, True, False], [False, True, False, False], [7, 8, 9, 10]
    )
    (from_demo, stats, _, held, slots, _), _ = hook(carry, nxt)
    np.testing.assert_array_equal(slots.valid, [True, False, False, False])
    assert float(slots.start[0]) == 1.0 and int(slots.step[0]) == 7 and int(stats.own_kept) == 1
    np.testing.assert_array_equal(held, [True, True, True, False])

    hp = HParams.create(reset_own=1.0)
    env = _StoredX()
    state, use = D.own_starts(env, slots, hp, jax.random.key(2), n)
    np.testing.assert_array_equal(use, [True] * n)
    np.testing.assert_array_equal(state.physics, [1.0] * n)  # only the kept pickup
    np.testing.assert_array_equal(state.step, [7] * n)
    empty = slots.replace(valid=jnp.zeros(n, bool))
    assert not bool(jnp.any(D.own_starts(env, empty, hp, jax.random.key(2), n)[1]))

    # Every env's episode ends and restarts at its own pickup: none counts towards the frontier.
    hook = D.reset_hook(state, jnp.float32(1.0), None, use, keep)
    ends = _held_states([5.0] * n, [False] * n, [True] * n, [3] * n)
    carry = _hook_carry([True] * n, 3, slots=slots)
    (from_demo, stats, _, held, slots2, _), started = hook(carry, ends)
    np.testing.assert_array_equal(from_demo, [False] * n)
    np.testing.assert_array_equal(slots2.active, [True] * n)
    np.testing.assert_array_equal(started.step, [7] * n)
    assert (int(stats.own_starts), int(stats.ended)) == (n, n)
