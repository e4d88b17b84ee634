"""``winjax export``: ONNX Runtime and the NumPy function compute the JAX policy's actions (to 1e-5 on
1,000 observations), the ONNX file of the default networks is small, and bad input is one clear line
that leaves nothing behind."""

import json
import os
import shutil
import sys

import driver_runs as runs
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from winjax import cli
from winjax.ppo import export as X
from winjax.ppo.checkpoint import CHECKPOINT_SUBDIR
from winjax.ppo.config import PPOConfig
from winjax.ppo.networks import make_networks
from winjax.ppo.normalize import ObsStats
from winjax.ppo.presets import preset
from winjax.ppo.train import LearnerState

ort = pytest.importorskip("onnxruntime")
pytest.importorskip("jax2onnx")

TINY = list(runs.TINY_TRAIN)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A checkpoint of two updates on the window env (quick preset, C MuJoCo)."""
    out = str(tmp_path_factory.mktemp("export") / "run")
    assert cli.main(["train", "--out", out, "--no-progress", "--set", *TINY, "run.budget_updates=2"]) == 0
    return out


def _learner(config: PPOConfig, obs_size: int, act_size: int, seed: int = 0):
    """Random weights of order 1 and normaliser statistics, built without compiling anything."""
    networks = make_networks(config, obs_size, act_size)
    shapes = jax.eval_shape(networks.init, jax.random.key(0), jnp.float32(0.0))
    rng = np.random.default_rng(seed)
    policy = jax.tree.map(lambda s: rng.normal(0.0, 0.5, s.shape).astype(np.float32), shapes.policy)
    stats = ObsStats(
        count=np.float32(50.0),
        mean=rng.normal(0.0, 2.0, obs_size).astype(np.float32),
        m2=(50.0 * rng.uniform(0.01, 9.0, obs_size)).astype(np.float32),
    )
    learner = LearnerState(
        params=shapes.replace(policy=policy, value=None), opt_state=None, obs_stats=stats, update_idx=None
    )
    return networks, learner


@pytest.mark.parametrize(
    "activation, policy, normalize",
    [("relu", "tanh", True), ("elu", "gaussian", False), ("swish", "tanh", True)],
)
def test_onnx_and_numpy_compute_the_networks_deterministic_action(activation, policy, normalize, tmp_path):
    config = PPOConfig(
        policy_hidden=(16, 8), activation=activation, policy=policy, normalize_obs=normalize, obs_clip=5.0
    )
    networks, learner = _learner(config, 6, 3)
    stats = learner.obs_stats
    z = np.random.default_rng(1).normal(0.0, 4.0, (X.CHECK_OBS, 6))
    obs = (stats.mean + np.sqrt(stats.m2 / stats.count) * z).astype(np.float32)
    want = jax.jit(lambda o: networks.dist(learner.params.policy, stats, o).mode())(obs)
    assert np.abs(np.asarray(want)).max() > 0.5  # the weights are large enough for a real comparison
    (tmp_path / X.ONNX_FILE).write_bytes(X.onnx_model(networks, learner))
    np.savez(tmp_path / X.NPZ_FILE, **X.numpy_arrays(networks, learner))
    (tmp_path / X.NUMPY_FILE).write_text(X.NUMPY_SOURCE)
    errors = X.check_export(str(tmp_path), lambda o: want, obs)
    assert set(errors) == {"onnxruntime", "numpy"} and max(errors.values()) <= X.TOLERANCE, errors


@pytest.mark.parametrize("name", ["default", "quick", "gpu"])
def test_the_onnx_file_of_the_default_networks_is_under_one_megabyte(name):
    config = PPOConfig() if name == "default" else preset(name).ppo
    for obs_size in (21, 38):  # the paper's observation and the rich one
        model = X.onnx_model(*_learner(config, obs_size, 7))
        assert 1_000 < len(model) < 1_000_000, (name, config.policy_hidden, len(model))


def test_export_check_end_to_end(run_dir, capsys):
    assert cli.main(["export", "--checkpoint", run_dir, "--check"]) == 0
    text = capsys.readouterr().out
    out = os.path.join(run_dir, "export")
    assert f"wrote {out}" in text and "obs ['batch', 38] -> action ['batch', 7]" in text
    assert "check: max abs error" in text and "1,000 observations" in text
    assert sorted(os.listdir(out)) == sorted([X.ONNX_FILE, X.NPZ_FILE, X.NUMPY_FILE, X.META_FILE])
    assert not [n for n in os.listdir(run_dir) if n.startswith(".export")]
    with open(os.path.join(out, X.META_FILE)) as f:
        meta = json.load(f)
    assert meta["env"]["name"] == "window" and meta["env"]["config"]["observation"] == "rich"
    assert meta["step"] == 2 and meta["seed"] == 0 and meta["sizes"] == {"obs": 38, "act": 7}
    assert meta["input"] == {"name": "obs", "dtype": "float32", "shape": ["batch", 38], "raw": True}
    assert meta["output"]["name"] == "action" and meta["policy"]["squash"] == "clip"
    check = meta["check"]
    assert check["observations"] == 1000 and set(check["max_abs_error"]) == {"onnxruntime", "numpy"}
    assert max(check["max_abs_error"].values()) <= 1e-5

    # The written files on their own: ONNX Runtime takes any batch; the NumPy file needs NumPy alone.
    from winjax.ppo.checkpoint import load_checkpoint

    policy = load_checkpoint(run_dir).policy(0)
    obs = np.random.default_rng(0).normal(0.0, 1.0, (3, 38)).astype(np.float32)
    runner = ort.InferenceSession(os.path.join(out, X.ONNX_FILE), providers=["CPUExecutionProvider"])
    for batch in (1, 3):
        got = runner.run(["action"], {"obs": obs[:batch]})[0]
        np.testing.assert_allclose(got, np.asarray(policy(obs[:batch])), atol=1e-5)
    code = (
        "import sys; sys.modules['jax'] = None; sys.path.insert(0, sys.argv[1]); import numpy as np; "
        "from policy import load; print(load(sys.argv[1] + '/policy.npz')(np.zeros(38, np.float32)).shape)"
    )
    import subprocess

    proc = subprocess.run([sys.executable, "-c", code, out], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip() == "(7,)", proc.stderr

    # An existing folder is kept unless --force.
    assert cli.main(["export", "--checkpoint", run_dir]) == 2
    assert "already exists: choose another --out, or pass --force" in capsys.readouterr().err
    assert cli.main(["export", "--checkpoint", os.path.join(run_dir, CHECKPOINT_SUBDIR), "--force"]) == 0
    with open(os.path.join(out, X.META_FILE)) as f:
        assert "check" not in json.load(f)  # replaced by the export without a check


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    return [line for line in err if line.startswith("winjax:")][-1]


def test_a_failed_check_exits_1_and_writes_nothing(run_dir, tmp_path, capsys, monkeypatch):
    off = X.NUMPY_SOURCE + "\n_exact = act\n\n\ndef act(w, obs):\n    return _exact(w, obs) + 1e-4\n"
    monkeypatch.setattr(X, "NUMPY_SOURCE", off)
    out = tmp_path / "failed"
    assert cli.main(["export", "--checkpoint", run_dir, "--out", str(out), "--check"]) == 1
    line = _one_line(capsys)
    assert line.startswith(
        "winjax: export check failed: the numpy export differs from the JAX policy by up to"
    )
    assert "nothing written" in line and os.listdir(tmp_path) == []


def _edited_copy(run_dir, tmp_path, edit):
    """A copy of the run whose checkpoint metadata ``edit`` changed."""
    copy = str(tmp_path / "copy")
    shutil.copytree(os.path.join(run_dir, CHECKPOINT_SUBDIR), os.path.join(copy, CHECKPOINT_SUBDIR))
    path = os.path.join(copy, CHECKPOINT_SUBDIR, "2", "meta", "metadata")
    with open(path) as f:
        meta = json.load(f)
    edit(meta)
    with open(path, "w") as f:
        json.dump(meta, f)
    return copy


def _unknown_env(meta):
    meta["env"] = {"name": None, "type": "robots.DoorEnv"}


def _other_observation(meta):
    meta["env"]["config"]["observation"] = "paper"


@pytest.mark.parametrize(
    "case, message",
    [
        ("missing", "winjax: error: no such checkpoint directory: "),
        ("empty", "winjax: error: no checkpoint in "),
        (_unknown_env, "the checkpoint's env (robots.DoorEnv) is not one winjax knows (window)"),
        (_other_observation, "the checkpoint's policy takes 38 observations and gives 7 actions, its env"),
        ("no extra", "winjax: error: ONNX export needs the 'export' extra (pip install 'winjax[export]')"),
        ("seed", "winjax: error: seed 3 out of range: the checkpoint has 1 seed(s)"),
    ],
)
def test_bad_input_is_one_clear_line_and_leaves_nothing(
    case, message, run_dir, tmp_path, capsys, monkeypatch
):
    checkpoint, argv = run_dir, []
    if case == "missing":
        checkpoint = str(tmp_path / "nowhere")
    elif case == "empty":
        checkpoint = str(tmp_path / "empty")
        os.makedirs(checkpoint)
    elif case == "no extra":
        monkeypatch.setitem(sys.modules, "jax2onnx", None)
    elif case == "seed":
        argv = ["--seed", "3"]
    else:
        checkpoint = _edited_copy(run_dir, tmp_path, case)
    out = tmp_path / "out"
    assert cli.main(["export", "--checkpoint", checkpoint, "--out", str(out), *argv]) == 2
    line = _one_line(capsys)
    assert message in line, line
    assert not out.exists() and not [n for n in os.listdir(tmp_path) if n.startswith(".out")]
