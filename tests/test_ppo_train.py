"""The training loop: tanh policy with value clipping and a KL stop, exact chunked continuation,
shapes under vmap, and config validation."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import ppo_programs as prog
import pytest

from winjax.ppo import HParams, PPOConfig, make_ppo, make_train, records, stack_hparams
from winjax.ppo import probes as P

PROBES = (P.ActionRewardProbe(target=0.5), P.DelayedActionProbe(target=-0.5))
CONFIG = dataclasses.replace(
    prog.CONFIG, policy="tanh", clip_value=True, target_kl=0.01, num_updates=150, demo_slot=0
)
HP = HParams.create(gamma=0.8, policy_lr=3e-3, value_lr=1e-2, value_clip_eps=0.5)
CHUNK = 50


def _ppo(index):
    return make_ppo(P.ProbeBank(PROBES, index), CONFIG)


def _lanes():
    index = jnp.arange(len(PROBES))
    return index, jax.random.split(jax.random.key(3), len(PROBES)), stack_hparams([HP] * len(PROBES))


@pytest.fixture(scope="package")
def trained():
    run = jax.jit(jax.vmap(lambda i, k, hp: _ppo(i).train(k, hp)))
    return jax.block_until_ready(run(*_lanes()))


def _chunk(i, carry, hp):
    return jax.lax.scan(lambda c, _: _ppo(i).update(c, hp), carry, None, length=CHUNK)


@functools.cache
def _init_program():
    return jax.jit(jax.vmap(lambda i, k, hp: _ppo(i).init(k, hp)))


@functools.cache
def _chunk_program():
    return jax.jit(jax.vmap(_chunk), donate_argnums=1)


@pytest.fixture(scope="package")
def chunked():
    """The same run as init + chunks of CHUNK scanned updates, as a checkpointing driver would do."""
    index, keys, hps = _lanes()
    carry = _init_program()(index, keys, hps)
    metrics = []
    for _ in range(CONFIG.num_updates // CHUNK):
        carry, m = _chunk_program()(index, carry, hps)
        # A driver would save `carry` here; a host round trip stands in for save and restore.
        carry = jax.tree.map(
            lambda x: (
                jax.random.wrap_key_data(np.asarray(jax.random.key_data(x)))
                if jnp.issubdtype(x.dtype, jax.dtypes.prng_key)
                else jnp.asarray(np.asarray(x))
            ),
            carry,
        )
        metrics.append(m)
    return carry, jax.tree.map(lambda *xs: jnp.concatenate(xs, axis=1), *metrics)


def _leaves(tree):
    return [
        np.asarray(jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else x)
        for x in jax.tree.leaves(tree)
    ]


def test_tanh_policy_learns_action_probes(trained):
    ppo = _ppo(0)
    for lane, probe in enumerate(PROBES):
        learner = jax.tree.map(lambda x, lane=lane: x[lane], trained.learner)
        action = ppo.act(learner, ppo.env.pad(probe.test_obs))
        np.testing.assert_allclose(action, probe.optimal_action(), atol=0.1)
        assert np.all(np.abs(action) < 1.0)


def test_kl_stop_ends_updates_early(trained):
    m = trained.metrics
    stopped, steps = np.asarray(m["ppo/kl_stopped"]), np.asarray(m["ppo/sgd_steps"])
    full = CONFIG.num_epochs * CONFIG.num_minibatches
    assert stopped.any(), "target_kl never triggered: the test would not exercise the stop"
    assert np.all(steps[stopped] < full) and np.all(steps[~stopped] == full)
    # The first step of an update is always taken: its KL is 0 (ratio 1 on agent rows).
    assert np.all(steps >= 1)


def test_chunked_run_equals_scanned_run(trained, chunked):
    carry, metrics = chunked
    a, b = _leaves(trained.carry), _leaves(carry)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    for x, y in zip(_leaves(trained.metrics), _leaves(metrics), strict=True):
        np.testing.assert_array_equal(x, y)


# The run files' columns of the update metrics (what the driver, the benchmark and their readers use).
ROW_COLUMNS = """update_idx episodes episode_return episode_length reward_mean policy_loss value_loss entropy
approx_kl clip_frac grad_norm explained_variance policy_std sgd_steps kl_stopped demo_active demo_rows
demo_ratio demo_clip_frac demo_abs_adv demo_abs_adv_raw demo_adv_mean demo_adv_raw_mean
demo_log_ratio_mean demo_log_ratio_std demo_ratio_q10 demo_ratio_q50 demo_ratio_q90 demo_clip_frac_start
demo_grad_share dapg_loss sil_loss dapg_weight sil_rows reset_starts reset_ended reset_successes reset_collisions
reset_timeouts reset_picked reset_own_starts reset_own_ended reset_own_successes reset_own_kept reset_own_slots reset_task_ended
reset_task_successes reset_back
reset_frontier_steps reset_frontier_rate reset_forward reset_probability reset_width nonfinite_rows nonfinite_grads env_nonfinite_resets
nonfinite_actions""".split()


def test_namespaced_metrics_keep_the_run_files_columns(trained):
    assert all("/" in name for name in trained.metrics)
    flat = vars(records.flat_metrics(trained.metrics))
    assert sorted(flat) == sorted(ROW_COLUMNS)
    np.testing.assert_array_equal(flat["reset_back"], trained.metrics["reset/frontier"])
    np.testing.assert_array_equal(flat["reset_forward"], -1)  # no curriculum: its neutral value


def test_nonfinite_actions_are_counted(trained):
    """A normal run emits none; a policy whose log std went NaN emits NaN for every action of its lane."""
    assert np.all(np.asarray(trained.metrics["health/nonfinite_actions"]) == 0)
    index, keys, hps = _lanes()
    carry = _init_program()(index, keys, hps)

    def poison(path, x):  # lane 1's log std
        return x.at[1].set(jnp.nan) if jax.tree_util.keystr(path).endswith("['log_std']") else x

    params = carry.learner.params
    params = params.replace(policy=jax.tree_util.tree_map_with_path(poison, params.policy))
    carry = carry.replace(learner=carry.learner.replace(params=params))
    _, metrics = _chunk_program()(index, carry, hps)
    counts = np.asarray(metrics["health/nonfinite_actions"])
    assert np.all(counts[0] == 0) and np.all(counts[1] == CONFIG.batch_size), counts


def test_vmapped_train_shapes_without_compiling():
    train = make_train(prog.bank(0), prog.CONFIG)
    keys = jax.random.split(jax.random.key(0), 3)
    out = jax.eval_shape(jax.vmap(train), keys, stack_hparams([prog.HP] * 3))
    assert out.metrics["train/episode_return"].shape == (3, prog.CONFIG.num_updates)
    assert out.carry.env_state.obs.shape == (3, prog.CONFIG.num_envs, prog.bank().observation_size)
    assert out.learner.update_idx.shape == (3,)
    assert out.learner.params.policy["params"]["log_std"].dtype == jnp.float32


def test_hparams_have_fixed_dtypes():
    hp = HParams.create(policy_lr=1, demo_updates=5)
    assert hp.policy_lr.dtype == jnp.float32 and not hp.policy_lr.weak_type
    assert hp.demo_updates.dtype == jnp.int32
    paper = HParams.paper()
    assert float(paper.gamma) == pytest.approx(0.99) and int(paper.demo_updates) == 20


def test_config_validation():
    with pytest.raises(ValueError, match="divisible"):
        PPOConfig(num_envs=3, unroll_length=3, num_minibatches=2)
    with pytest.raises(ValueError, match="demo_slot"):
        PPOConfig(num_envs=2, unroll_length=2, num_minibatches=1, demo_slot=5)
    with pytest.raises(ValueError, match="demo_slot is 0"):
        make_ppo(prog.bank(0), dataclasses.replace(prog.CONFIG, demo_slot=0), prog.demos())
    paper = PPOConfig.paper()
    assert paper.batch_size == 4000 and paper.num_envs == 1 and hash(paper) == hash(PPOConfig.paper())
