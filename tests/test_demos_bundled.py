"""The ten bundled demonstrations: manifest, checksums, the validator's verdict, the learner's DemoSet."""

import os
import time

import numpy as np
import pytest

from winjax.demos.bundled import (
    BUNDLED_DIR,
    bundled_env_config,
    load_bundled,
    read_manifest,
    regeneration_problems,
    sha256,
)
from winjax.demos.preprocess import to_demo_set
from winjax.demos.validate import format_report, validate
from winjax.env import make_env


@pytest.fixture(scope="module")
def env():
    return make_env(bundled_env_config())


@pytest.fixture(scope="module")
def bundled(env):
    return load_bundled(env)


def test_manifest_lists_ten_checksummed_demos_of_the_papers_lengths(env):
    manifest = read_manifest()
    files = manifest["files"]
    assert len(files) == 10 and manifest["scene_hash"] == env.scene.config_hash
    for f in files:
        path = os.path.join(BUNDLED_DIR, f["file"])
        assert sha256(path) == f["sha256"] and os.path.getsize(path) == f["bytes"]
        assert 5800 <= f["length"] <= 7900
    assert manifest["total_bytes"] == sum(f["bytes"] for f in files) < 12_000_000
    assert len({f["seed"] for f in files}) == 10
    scores = [f["score"] for f in files]
    assert max(scores) - min(scores) > 1.0  # they differ in quality


def test_bundled_demos_pass_the_validator(env, bundled):
    t0 = time.perf_counter()
    reports = validate(env, bundled, length_range=(5800, 7900))
    seconds = time.perf_counter() - t0
    print(format_report(reports, f"bundled ({seconds:.1f} s)"))
    assert len(reports) == 10 and all(r.usable for r in reports)
    assert all(r.replay_error == 0.0 and r.installed and not r.collided for r in reports)
    manifest = read_manifest()["files"]
    for r, f in zip(reports, manifest, strict=True):
        assert r.length == f["length"] and abs(r.score - f["score"]) < 0.01


def test_bundled_demos_become_the_learners_demo_set(env, bundled):
    demo_set, info = to_demo_set(bundled, env.consts.max_delta, n_rows=256, seed=0)
    assert demo_set.obs.shape == (10, 256, 21) and bool(np.asarray(demo_set.mask).all())
    reward = np.asarray(demo_set.reward)
    assert np.all(np.sum(reward == 1.0, axis=1) == 1) and np.all(reward[:, -1] == 2.0)
    np.testing.assert_allclose(np.asarray(demo_set.log_prob), np.log(0.75), rtol=1e-6)
    assert np.abs(np.asarray(demo_set.action)).max() <= 0.999
    assert info.total_clipped >= 0 and len(info.kept) == 10


@pytest.mark.slow
def test_bundled_demos_install_when_replayed_in_mjx(bundled):
    """MJX on a CPU is slow (minutes): run with ``-m slow``, best on a GPU."""
    from winjax.demos.replay import replay

    mjx_env = make_env(bundled_env_config(backend="mjx"))
    for r in replay(mjx_env, bundled):
        assert r.installed[-1] and r.grasped[-1] and not r.collided.any()


def test_rich_observations_of_demo_states_match_the_envs_own(bundled):
    """``to_demo_set(env=rich_env)`` gives the env's rich observation of each kept state."""
    import dataclasses

    from winjax.demos.preprocess import observations_for, select_states
    from winjax.demos.replay import replay

    rich = make_env(dataclasses.replace(bundled_env_config(), observation="rich"))
    demos = bundled.select([0])
    (rep,) = replay(rich, demos)
    ep = demos.episode(0)
    kept = select_states(len(ep["actions"]) + 1, ep["key_states"], 64, "paper", np.random.default_rng(0))
    kept = kept[kept >= 1]
    mine = observations_for(rich, demos, 0, kept)
    envs = rep.obs[kept - 1]  # replay row t-1 is the state s_t
    assert mine.shape == (len(kept), rich.observation_size) == envs.shape
    np.testing.assert_array_equal(mine[:, :28], envs[:, :28])  # 21 numbers + joint velocities
    np.testing.assert_array_equal(mine[:, -1], envs[:, -1])  # grasp flag
    # Tool position and relative vectors: one forward-kinematics definition for both.
    np.testing.assert_allclose(mine[:, 28:38], envs[:, 28:38], atol=1e-6)
    demo_set, _ = to_demo_set(demos, rich.consts.max_delta, 64, env=rich)
    assert demo_set.obs.shape == (1, 64, rich.observation_size)
    # A replayed step rebuilt as an EnvState (welds included): the same state, before and after pickup.
    pick = int(ep["key_states"][1])
    for t in (pick // 2, len(rep.obs) - 1):
        obs = np.asarray(rep.state(rich, t).obs)
        np.testing.assert_allclose(obs[:-1], rep.obs[t, :-1], atol=1e-6)
        assert obs[-1] == rep.obs[t, -1] == float(t >= pick - 1)
    with pytest.raises(IndexError, match="of a replay of"):
        rep.state(rich, len(rep.obs))


def test_target_observations_of_demo_states_match_the_envs_own(bundled):
    """``observation="targets"``: a demo state's servo targets are those the env holds there, from the
    first state (the recorded start's) to the last."""
    import dataclasses

    from winjax.demos.preprocess import observations_for
    from winjax.demos.recorder import initial_state
    from winjax.demos.replay import replay

    env = make_env(dataclasses.replace(bundled_env_config(), observation="targets"))
    demos = bundled.select([1])
    (rep,) = replay(env, demos)
    n = len(demos.episode(0)["actions"])
    mine = observations_for(env, demos, 0, np.arange(n + 1))
    assert mine.shape == (n + 1, 28) == (n + 1, env.observation_size)
    np.testing.assert_array_equal(mine[1:], rep.obs)
    np.testing.assert_array_equal(mine[0], np.asarray(initial_state(env, demos.episode(0)).obs))
    np.testing.assert_array_equal(mine[1:, 21:], demos.episode(0)["ctrl"])


def test_make_bundled_regenerates_a_shipped_demo_as_its_manifest_promises(tmp_path):
    """Seed 5 (the shortest) regenerated on this machine keeps the manifest's cross-machine promise:
    integer arrays, lengths, key states and metadata exactly; states within 1e-9 (or one float32 ulp:
    they are stored as float32); actions within a few float32 ulps (the expert's IK goes through
    LAPACK, whose kernels differ between CPU families). Byte identity holds only on the machine type
    that generated the files, so it is not asserted."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "make_bundled", os.path.join(BUNDLED_DIR, "make_bundled.py")
    )
    make_bundled = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make_bundled)
    manifest = read_manifest()
    promise = manifest["reproducibility"]["across_machines"]
    assert promise == make_bundled.REPRODUCIBILITY["across_machines"]
    shipped = next(f for f in manifest["files"] if f["seed"] == 5)
    assert make_bundled.main(["--out", str(tmp_path), "--count", "1", "--first-seed", "5"]) == 0
    made = read_manifest(str(tmp_path))["files"][0]
    assert (made["seed"], made["length"], made["key_states"]) == (5, shipped["length"], shipped["key_states"])
    problems = regeneration_problems(
        os.path.join(BUNDLED_DIR, shipped["file"]), str(tmp_path / "demo_00.npz"), promise
    )
    assert problems == []


def test_the_regeneration_promise_allows_a_few_ulps_of_actions_and_nothing_else(tmp_path):
    promise = read_manifest()["reproducibility"]["across_machines"]
    src = os.path.join(BUNDLED_DIR, "demo_05.npz")
    with np.load(src) as d:
        arrays = {k: d[k] for k in d.files}

    def variant(name, change):
        out = dict(arrays)
        out[name] = change(out[name].copy())
        path = str(tmp_path / f"{name}.npz")
        np.savez(path, **out)
        return regeneration_problems(src, path, promise)

    one_ulp = lambda x: np.nextafter(x, np.float32(np.inf)).astype(x.dtype)  # noqa: E731
    assert variant("actions", one_ulp) == []
    assert variant("actions", lambda x: x + np.float32(1e-4)) != []
    assert variant("qvel", one_ulp) == []
    assert variant("qvel", lambda x: one_ulp(one_ulp(one_ulp(x)))) != []
    assert variant("key_states", lambda x: x + 1) == ["key_states: not equal"]
