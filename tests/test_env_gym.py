"""The gymnasium faces of the task (winjax/env/gym.py): gymnasium's own checker for the single env,
and its vector conventions (same-step autoreset, final observation and info, seeding) for the batch,
compared step by step with gymnasium's SyncVectorEnv over single envs. C MuJoCo, four-step episodes."""

import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from gymnasium.vector import AutoresetMode, SyncVectorEnv  # noqa: E402

from winjax.env import EnvConfig, make_env  # noqa: E402
from winjax.env.gym import INFO_KEYS, WindowEnv, WindowVectorEnv  # noqa: E402

HORIZON = 4


@pytest.fixture(scope="module")
def env():
    return make_env(EnvConfig(backend="c", nthread=1, max_steps=HORIZON))


@pytest.fixture(scope="module")
def actions():
    return np.random.default_rng(0).uniform(-1, 1, (HORIZON + 2, 3, 7)).astype(np.float32)


def test_the_single_env_passes_gymnasiums_checker(env):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(WindowEnv(env=env), skip_render_check=True)
    # The observation is unbounded (velocities, positions): the only warnings are about that.
    assert all("infinity" in str(w.message) for w in caught), [str(w.message) for w in caught]


def test_the_single_env_ends_with_its_last_observation_and_the_truncation_flag(env, actions):
    e = WindowEnv(env=env)
    obs, info = e.reset(seed=3)
    assert obs.dtype == np.float32 and e.observation_space.contains(obs) and set(info) == set(INFO_KEYS)
    for t in range(HORIZON):
        last, reward, terminated, truncated, info = e.step(actions[t, 0])
        assert isinstance(reward, float) and type(terminated) is bool and type(truncated) is bool
        assert (terminated, truncated) == (False, t == HORIZON - 1)
        assert not np.array_equal(last, obs)
        obs = last
    again, _ = e.reset(seed=3)
    assert not np.array_equal(again, last)  # a new episode, not the one that ended
    other = WindowEnv(env=env)
    np.testing.assert_array_equal(other.reset(seed=3)[0], again)
    np.testing.assert_array_equal(other.step(actions[0, 0])[0], e.step(actions[0, 0])[0])


def test_the_vector_env_matches_gymnasiums_same_step_autoreset(env, actions):
    ours = WindowVectorEnv(3, env=env)
    theirs = SyncVectorEnv([lambda: WindowEnv(env=env)] * 3, autoreset_mode=AutoresetMode.SAME_STEP)
    assert ours.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert ours.observation_space == theirs.observation_space and ours.action_space == theirs.action_space
    o1, i1 = ours.reset(seed=7)
    o2, i2 = theirs.reset(seed=7)
    np.testing.assert_allclose(o1, o2, rtol=1e-6, atol=1e-6)
    assert i1.keys() == i2.keys()
    for t in range(HORIZON):
        o1, r1, te1, tr1, i1 = ours.step(actions[t])
        o2, r2, te2, tr2, i2 = theirs.step(actions[t])
        assert o1.dtype == o2.dtype and r1.dtype == r2.dtype and te1.dtype == tr1.dtype == np.bool_
        np.testing.assert_allclose(r1, r2, rtol=1e-5, atol=1e-7)
        np.testing.assert_array_equal(te1, te2)
        np.testing.assert_array_equal(tr1, tr2)
        assert i1.keys() == i2.keys(), (sorted(i1), sorted(i2))
        if t < HORIZON - 1:
            np.testing.assert_allclose(o1, o2, rtol=1e-6, atol=1e-6)
    # Every episode hit the time limit: truncated, not terminated, its last observation in the info.
    assert tr1.all() and not te1.any() and i1["_final_obs"].all() and i1["_final_info"].all()
    for k in range(3):
        np.testing.assert_allclose(i1["final_obs"][k], i2["final_obs"][k], rtol=1e-6, atol=1e-6)
        assert not np.allclose(o1[k], i1["final_obs"][k])  # the returned observation starts anew
    for key in INFO_KEYS:
        np.testing.assert_array_equal(i1["final_info"][key], i2["final_info"][key])
    # The next step continues the new episodes.
    _, _, te, tr, info = ours.step(actions[HORIZON])
    assert not (te | tr).any() and "final_obs" not in info
    assert ours.observation_space.contains(o1)


def test_the_vector_env_is_seeded_as_gymnasium_seeds(env):
    v = WindowVectorEnv(2, env=env)
    a, _ = v.reset(seed=11)
    b, _ = v.reset(seed=11)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a[1], WindowEnv(env=env).reset(seed=12)[0])  # sub-env i: seed + i
    c, _ = v.reset()
    assert not np.array_equal(a, c)
    with pytest.raises(ValueError, match="num_envs must be a positive integer"):
        WindowVectorEnv(0, env=env)
    with pytest.raises(RuntimeError, match="before reset"):
        WindowVectorEnv(1, env=env).step(np.zeros((1, 7)))
