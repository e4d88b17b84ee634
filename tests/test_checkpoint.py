"""Orbax checkpoints: a save that dies midway leaves the previous one the latest, and a checkpoint
loads for evaluation in one call."""

import os
import shutil

import driver_runs as runs
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from winjax.ppo import checkpoint as ckpt


def _copy_run(name):
    src = runs.straight().out_dir
    dst = os.path.join(runs.base_dir(), name)
    shutil.copytree(src, dst)
    return dst


def test_load_checkpoint_and_policy_in_one_call():
    r = runs.straight()
    ck = ckpt.load_checkpoint(r.out_dir)
    assert ck.step == 12 and ck.seeds == runs.SEEDS and ck.config == runs.CONFIG
    assert ck.history["updates"] == r.history["updates"]
    np.testing.assert_array_equal(np.asarray(ck.hparams.policy_lr), np.asarray(r.hparams.policy_lr))
    obs = jnp.array([[-1.0], [1.0]])
    for seed in range(runs.SEEDS):
        np.testing.assert_array_equal(ckpt.load_policy(r.out_dir, seed)(obs), r.policy(seed)(obs))
    with pytest.raises(ValueError, match="cannot be rebuilt"):
        ck.make_env()  # a probe: only the window env is rebuilt from a checkpoint
    with pytest.raises(FileNotFoundError):
        ckpt.load_checkpoint(os.path.join(runs.base_dir(), "nowhere"))


def test_a_save_killed_midway_leaves_the_previous_checkpoint():
    out = _copy_run("crash")
    directory = os.path.join(out, ckpt.CHECKPOINT_SUBDIR)
    r = runs.straight()
    with ckpt.CheckpointStore(directory) as store:
        assert store.latest_step() == 12
        keys = jax.random.split(jax.random.key(0), 4)
        # The arrays are written first; the metadata then fails to serialise, as a crash would stop it.
        with pytest.raises(TypeError):
            store.save(16, r.carry, keys, {"history": object()})
        assert store.latest_step() == 12
    # A process killed mid-write leaves orbax's temporary directory behind: it is never read as a step.
    os.makedirs(os.path.join(directory, "20.orbax-checkpoint-tmp-1234", "learner"))
    assert ckpt.load_checkpoint(out).step == 12
    resumed = runs.run("crash", resume=True, budget=runs.Budget(updates=12))
    assert resumed.updates == 12 and resumed.history == r.history


def test_configs_round_trip_through_json():
    from winjax.env import EnvConfig
    from winjax.ppo import HParams, PPOConfig

    cfg = PPOConfig.paper()
    assert ckpt.ppo_config_from_json(ckpt.ppo_config_to_json(cfg)) == cfg
    hp = HParams.paper()
    back = ckpt.hparams_from_json(ckpt.hparams_to_json(hp))
    for a, b in zip(jax.tree.leaves(back), jax.tree.leaves(hp), strict=True):
        assert a.dtype == b.dtype and np.asarray(a) == np.asarray(b)

    class FakeEnv:  # env_to_json only reads .config of a window env; rebuilding needs the real one
        pass

    record = {"kind": "window", "config": __import__("dataclasses").asdict(EnvConfig(max_steps=7))}
    import json

    record = json.loads(json.dumps(record))
    env = ckpt.env_from_json(record)
    assert env.config == EnvConfig(max_steps=7)
    assert ckpt.env_to_json(FakeEnv())["kind"] == "custom"


def test_zero_size_leaves_round_trip_through_a_store(tmp_path):
    # MJX Warp's data has empty fields, which orbax refuses to write: they are left out and rebuilt.
    tree = {"a": jnp.arange(3.0), "empty": jnp.zeros((0, 4), jnp.int32), "key": jax.random.key(3)}
    flat = ckpt._flat(tree)
    assert sorted(flat) == ["00000", "00002"]
    abstract = jax.eval_shape(lambda: tree)
    back = ckpt._unflat(abstract, flat)
    assert back["empty"].shape == (0, 4) and back["empty"].dtype == jnp.int32
    np.testing.assert_array_equal(back["a"], tree["a"])
    np.testing.assert_array_equal(jax.random.key_data(back["key"]), jax.random.key_data(tree["key"]))
    with pytest.raises(ValueError, match="checkpoint has 2 arrays where this run's state has 3"):
        ckpt._unflat(jax.eval_shape(lambda: dict(tree, empty=jnp.zeros((1, 4)))), flat)
