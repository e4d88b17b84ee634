"""A checkpoint's deterministic policy out of JAX: an ONNX model, a NumPy function, and their metadata.

`export_policy` writes one folder (atomically: a temporary folder renamed when complete):

* ``policy.onnx``: input ``obs`` float32 ``[batch, obs_size]`` (the raw observation: the normaliser is
  in the graph), output ``action`` float32 ``[batch, act_size]`` in [-1, 1]; ``batch`` is dynamic;
* ``policy.npz`` and ``policy.py``: the same function in NumPy alone (`numpy_arrays`, `NUMPY_SOURCE`);
* ``policy.json``: the env (registry name and config), sizes, names, step, seed and versions.

Both compute what `winjax.ppo.train.PPO.act` computes without a key: normalise and clip the observation,
run the policy MLP, then tanh (``policy="tanh"``) or clip to [-1, 1] (``"gaussian"``) its mean.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import json
import logging
import os
import shutil
import tempfile
from importlib import metadata

import jax
import jax.numpy as jnp
import numpy as np

from winjax.env import registry
from winjax.env.config import EnvConfig
from winjax.ppo.checkpoint import Checkpoint, config_from_json
from winjax.ppo.networks import Networks, make_networks
from winjax.ppo.normalize import obs_std
from winjax.ppo.train import LearnerState

EXTRA = "export"
ONNX_FILE, NPZ_FILE, NUMPY_FILE, META_FILE = "policy.onnx", "policy.npz", "policy.py", "policy.json"
INPUT, OUTPUT = "obs", "action"
# ONNX Runtime has run opset 17 since 1.14: older runtimes on robot computers load the file too.
OPSET = 17
CHECK_OBS = 1000
TOLERANCE = 1e-5
FORMAT = 1


class CheckFailed(Exception):
    """An exported policy differs from the JAX policy by more than `TOLERANCE` (nothing was written)."""


def _policy_function(networks: Networks, learner: LearnerState):
    """``obs[..., obs] -> action[..., act]``: `PPO.act`'s deterministic path, as a pure JAX function."""
    return lambda obs: networks.dist(learner.params.policy, learner.obs_stats, obs).mode()


def _import_extra(name: str):
    """The module ``name`` of the `EXTRA` extra, or a one-line ImportError naming the extra."""
    try:
        return importlib.import_module(name)
    except ImportError as e:
        raise ImportError(
            f"ONNX export needs the '{EXTRA}' extra (pip install 'winjax[{EXTRA}]'): no module named "
            f"{e.name!r}"
        ) from None


def onnx_model(networks: Networks, learner: LearnerState) -> bytes:
    """The serialised ONNX model of the deterministic policy (input `INPUT`, output `OUTPUT`)."""
    jax2onnx = _import_extra("jax2onnx")
    # jax2onnx loads all its plugins on the first conversion and logs a traceback for each it cannot
    # (dm_pix's, on newer jax): none of them is one a policy MLP uses.
    plugins = logging.getLogger("jax2onnx.plugins.plugin_system")
    level = plugins.level
    plugins.setLevel(logging.ERROR)
    try:
        model = jax2onnx.to_onnx(
            _policy_function(networks, learner),
            [("batch", networks.obs_size)],
            model_name="winjax_policy",
            opset=OPSET,
            input_names=[INPUT],
            output_names=[OUTPUT],
        )
    finally:
        plugins.setLevel(level)
    return model.SerializeToString()


def numpy_arrays(networks: Networks, learner: LearnerState) -> dict[str, np.ndarray]:
    """The arrays of ``policy.npz``: ``obs_mean``, ``obs_std``, ``obs_clip`` (the identity, clip inf,
    where the run did not normalise), ``kernel_i`` ``[in, out]`` and ``bias_i`` of each of ``layers``
    dense layers (the last gives the action mean), ``activation`` (between layers) and ``squash``
    (tanh, else clip to [-1, 1])."""
    stats = learner.obs_stats
    if networks.normalize:
        mean, std, clip = stats.mean, obs_std(stats, networks.obs_std_floor), networks.obs_clip
    else:
        mean, std, clip = jnp.zeros_like(stats.mean), jnp.ones_like(stats.mean), np.inf
    mlp = learner.params.policy["params"]["MLP_0"]
    layers = [mlp[f"Dense_{i}"] for i in range(len(mlp))]
    arrays = {
        "obs_mean": np.asarray(mean, np.float32),
        "obs_std": np.asarray(std, np.float32),
        "obs_clip": np.float32(clip),
        "layers": np.int64(len(layers)),
        "activation": np.str_(networks.policy_net.activation),
        "squash": np.bool_(networks.squash),
    }
    for i, layer in enumerate(layers):
        arrays[f"kernel_{i}"] = np.asarray(layer["kernel"], np.float32)
        arrays[f"bias_{i}"] = np.asarray(layer["bias"], np.float32)
    return arrays


NUMPY_SOURCE = '''"""A winjax policy in NumPy alone, written by `winjax export` beside policy.npz and policy.json.

    from policy import load
    act = load("policy.npz")
    action = act(obs)  # obs float32 [..., obs_size] (raw) -> action float32 [..., act_size] in [-1, 1]
"""

import numpy as np

ACTIVATIONS = {
    "tanh": np.tanh,
    "relu": lambda x: np.maximum(x, 0),
    "elu": lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, 0))),
    "swish": lambda x: x * (0.5 * np.tanh(0.5 * x) + 0.5),  # x * sigmoid(x), without overflow
}


def load(path):
    """The policy of an exported ``policy.npz``: ``act(obs) -> action``."""
    with np.load(path, allow_pickle=False) as f:
        w = {name: f[name] for name in f.files}
    return lambda obs: act(w, obs)


def act(w, obs):
    """The deterministic action for raw observations ``obs`` under the weights ``w``."""
    x = np.asarray(obs, np.float32)
    x = np.clip((x - w["obs_mean"]) / w["obs_std"], -w["obs_clip"], w["obs_clip"])
    n, f = int(w["layers"]), ACTIVATIONS[str(w["activation"])]
    for i in range(n):
        x = x @ w[f"kernel_{i}"] + w[f"bias_{i}"]
        if i < n - 1:
            x = f(x)
    return np.tanh(x) if w["squash"] else np.clip(x, -1, 1)
'''


def check_observations(env, learner: LearnerState, key: jax.Array, n: int = CHECK_OBS) -> np.ndarray:
    """f32[n, obs]: half the observations of real env states (resets, then random actions), half
    random at the normaliser's scale (standardised values of std 4, so some lie past its clip)."""
    envs, n_env = 50, n // 2
    steps = -(-n_env // envs) - 1
    k_reset, k_act, k_norm = jax.random.split(key, 3)

    def rollout(keys, actions):
        first = jax.vmap(env.reset)(keys)

        def body(state, action):
            state = jax.vmap(env.step)(state, action)
            return state, state.obs

        _, obs = jax.lax.scan(body, first, actions)
        return jnp.concatenate([first.obs[None], obs]).reshape(-1, env.observation_size)

    actions = jax.random.uniform(k_act, (steps, envs, env.action_size), minval=-1.0, maxval=1.0)
    real = np.asarray(jax.jit(rollout)(jax.random.split(k_reset, envs), actions))[:n_env]
    stats = learner.obs_stats
    z = 4.0 * jax.random.normal(k_norm, (n - n_env, env.observation_size))
    scaled = np.asarray(stats.mean + obs_std(stats) * z)
    return np.concatenate([real, scaled]).astype(np.float32)


def _import_numpy_policy(folder: str):
    spec = importlib.util.spec_from_file_location("winjax_exported_policy", os.path.join(folder, NUMPY_FILE))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.load(os.path.join(folder, NPZ_FILE))


def check_export(folder: str, jax_policy, obs: np.ndarray) -> dict[str, float]:
    """Max abs error against ``jax_policy`` on ``obs`` of the folder's ONNX model (under ONNX Runtime)
    and NumPy function: ``{"onnxruntime": e, "numpy": e}`` (inf where an output is not finite)."""
    onnxruntime = _import_extra("onnxruntime")
    runner = onnxruntime.InferenceSession(os.path.join(folder, ONNX_FILE), providers=["CPUExecutionProvider"])
    want = np.asarray(jax_policy(obs))
    got = {
        "onnxruntime": runner.run([OUTPUT], {INPUT: obs})[0],
        "numpy": _import_numpy_policy(folder)(obs),
    }
    errors = {}
    for name, out in got.items():
        ok = out.shape == want.shape and np.isfinite(out).all() and np.isfinite(want).all()
        errors[name] = float(np.max(np.abs(out - want))) if ok else float("inf")
    return errors


def _env(ck: Checkpoint):
    """The checkpoint's env, rebuilt on the C backend (the observations are the same; MJX and Warp
    need not be there), and checked against the sizes the checkpoint's networks were built for."""
    record = ck.meta["env"]
    if record.get("name") not in registry.ENVS:
        found = record.get("name") or record.get("type")
        raise ValueError(
            f"{ck.path}: the checkpoint's env ({found}) is not one winjax knows "
            f"({', '.join(sorted(registry.ENVS))}): an export records its env by registry name"
        )
    spec = registry.ENVS[record["name"]]
    config = config_from_json(spec.config_type, record["config"])
    if isinstance(config, EnvConfig):
        config = dataclasses.replace(config, backend="c", nthread=1)
    env = spec.make(config)
    sizes = ck.meta["sizes"]
    if (env.observation_size, env.action_size) != (sizes["obs"], sizes["act"]):
        raise ValueError(
            f"{ck.path}: the checkpoint's policy takes {sizes['obs']} observations and gives {sizes['act']} "
            f"actions, its env ({record['name']}) {env.observation_size} and {env.action_size}: it was "
            "written by another version of the env"
        )
    return env


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def export_metadata(ck: Checkpoint, seed: int, networks: Networks) -> dict:
    """What ``policy.json`` holds: enough for a controller to know what it loads."""
    sizes = ck.meta["sizes"]
    return {
        "format": FORMAT,
        "env": {"name": ck.meta["env"]["name"], "config": ck.meta["env"]["config"]},
        "checkpoint": ck.path,
        "step": ck.step,
        "seed": seed,
        "input": {"name": INPUT, "dtype": "float32", "shape": ["batch", sizes["obs"]], "raw": True},
        "output": {"name": OUTPUT, "dtype": "float32", "shape": ["batch", sizes["act"]], "range": [-1, 1]},
        "sizes": {"obs": sizes["obs"], "act": sizes["act"]},
        "policy": {
            "hidden": list(ck.config.policy_hidden),
            "activation": ck.config.activation,
            "squash": "tanh" if networks.squash else "clip",
            "normalize_obs": networks.normalize,
            "obs_clip": networks.obs_clip if networks.normalize else None,
        },
        "files": {"onnx": ONNX_FILE, "npz": NPZ_FILE, "numpy": NUMPY_FILE},
        "onnx_opset": OPSET,
        "versions": {name: _version(name) for name in ("winjax", "jax", "jax2onnx", "onnx")},
    }


@dataclasses.dataclass(frozen=True)
class Export:
    """What `export_policy` wrote: the folder, its metadata and, after a check, the errors."""

    path: str
    meta: dict
    errors: dict[str, float] | None


def export_policy(
    ck: Checkpoint,
    out: str,
    seed: int = 0,
    check: bool = False,
    force: bool = False,
    key: jax.Array | None = None,
) -> Export:
    """Writes seed ``seed``'s deterministic policy of ``ck`` to the folder ``out`` (see the module).

    Args:
        ck: a `load_checkpoint` result.
        out: the folder to write; it must not exist unless ``force`` (then it is replaced).
        seed: which of the checkpoint's seeds.
        check: compare both exports with the JAX policy on `CHECK_OBS` observations
            (`check_observations`) first; above `TOLERANCE`, `CheckFailed` and nothing is written.
        key: the check's observations (default ``jax.random.key(0)``).
    """
    out = os.path.abspath(os.path.expanduser(out))
    if os.path.lexists(out) and not force:
        raise ValueError(f"{out} already exists: choose another --out, or pass --force to replace it")
    learner = ck.seed_learner(seed)
    env = _env(ck)
    if check:
        _import_extra("onnxruntime")
    sizes = ck.meta["sizes"]
    networks = make_networks(ck.config, sizes["obs"], sizes["act"])
    model = onnx_model(networks, learner)
    meta = export_metadata(ck, seed, networks)
    parent = os.path.dirname(out)
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=f".{os.path.basename(out)}.tmp-", dir=parent)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)  # mkdtemp's folder is private; the export is a plain folder
        with open(os.path.join(tmp, ONNX_FILE), "wb") as f:
            f.write(model)
        np.savez(os.path.join(tmp, NPZ_FILE), **numpy_arrays(networks, learner))
        with open(os.path.join(tmp, NUMPY_FILE), "w") as f:
            f.write(NUMPY_SOURCE)
        errors = None
        if check:
            obs = check_observations(env, learner, jax.random.key(0) if key is None else key)
            errors = check_export(tmp, ck.policy(seed), obs)
            worst = max(errors, key=errors.get)
            if errors[worst] > TOLERANCE:
                raise CheckFailed(
                    f"the {worst} export differs from the JAX policy by up to {errors[worst]:.2e} (more "
                    f"than {TOLERANCE:g}) on {len(obs):,} observations: nothing written to {out}"
                )
            meta["check"] = {"observations": len(obs), "tolerance": TOLERANCE, "max_abs_error": errors}
        with open(os.path.join(tmp, META_FILE), "w") as f:
            json.dump(meta, f, indent=1)
        _replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return Export(path=out, meta=meta, errors=errors)


def _replace(tmp: str, out: str) -> None:
    """Renames ``tmp`` to ``out``; an ``out`` already there is moved aside first and removed after."""
    if not os.path.lexists(out):
        os.rename(tmp, out)
        return
    old = tempfile.mkdtemp(prefix=f".{os.path.basename(out)}.old-", dir=os.path.dirname(out))
    aside = os.path.join(old, "previous")
    os.rename(out, aside)
    os.rename(tmp, out)
    shutil.rmtree(old, ignore_errors=True)


__all__ = [
    "CHECK_OBS",
    "CheckFailed",
    "Export",
    "NUMPY_SOURCE",
    "TOLERANCE",
    "check_export",
    "check_observations",
    "export_metadata",
    "export_policy",
    "numpy_arrays",
    "onnx_model",
]
