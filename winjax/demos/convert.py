"""Other formats: robomimic HDF5, Minari datasets, and the paper's CSV log of 21-number states.

robomimic (``data/demo_<i>``): ``actions``, ``rewards``, ``dones``, ``states`` (flattened MuJoCo
state: time, qpos, qvel), ``obs/state`` and ``next_obs/state`` (the 21 numbers); the group's
``num_samples`` attribute; ``data`` has ``total`` and ``env_args`` (JSON). winjax also writes every
stored field under ``data/demo_<i>/winjax/`` and its metadata as ``data.attrs["winjax_metadata"]``,
so a file it wrote comes back exactly; a foreign robomimic file is read from ``obs/state`` (or
``states``), ``actions`` and ``rewards`` as a non-replayable set.

Minari (a dataset folder with ``data/main_data.hdf5`` and ``data/metadata.json``):
``episode_<i>/{observations (T+1, 21), actions, rewards, terminations, truncations, infos}``, with
winjax's stored fields in ``infos`` and its metadata in the dataset metadata (``winjax``).

CSV: one row per 1/60 s of the 21-number state (7 joint angles, window position + wxyz quaternion,
target position + quaternion), optional header line. Actions are the paper's joint changes
(normalised, clipped), rewards and key states follow the task rules on the logged states, and the
set is marked ``replayable: false`` (the velocities are finite differences).

All writers are atomic: a temporary file (or folder) beside the destination, then a rename.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile

import mujoco
import numpy as np

from winjax.demos.io import atomic_path, parse_metadata
from winjax.demos.schema import (
    ACT_SIZE,
    ARM_Q,
    FIELD_BY_NAME,
    OBS_SIZE,
    STORED,
    WINDOW_Q,
    DemoError,
    Demos,
    concat_episodes,
    make_metadata,
)

_WINJAX = "winjax"
OBS_COLUMNS = OBS_SIZE  # the paper's 21-number state


def _h5py():
    try:
        import h5py
    except ImportError as e:  # pragma: no cover - h5py is in the demos extra
        raise ImportError("robomimic/Minari files need h5py: pip install 'winjax[demos]'") from e
    return h5py


def _episode_fields(demos: Demos, e: int) -> dict[str, np.ndarray]:
    ep = demos.episode(e)
    return {name: np.asarray(ep[name]) for name in STORED if name != "offsets"}


def _from_episode_fields(fields: list[dict], source: str) -> dict:
    for f in fields:
        for name in STORED:
            if name != "offsets" and name not in f:
                # The words of the .npz reader's error (schema.with_derived): one message per fault.
                raise DemoError(source, name, "a stored array", "none (missing)")
    return concat_episodes(fields)


# -- robomimic ------------------------------------------------------------------------------------


def export_robomimic(demos: Demos, path: str) -> str:
    """Writes ``demos`` as a robomimic HDF5 file (atomically); returns the path."""
    h5py = _h5py()
    with atomic_path(path, ".hdf5") as tmp:
        with h5py.File(tmp, "w") as f:
            data = f.create_group("data")
            data.attrs["total"] = int(demos.lengths.sum())
            data.attrs["env_args"] = json.dumps(
                {"env_name": "winjax-window", "type": 1, "env_kwargs": demos.metadata["env"]}
            )
            data.attrs["winjax_metadata"] = json.dumps(demos.metadata, sort_keys=True)
            for e in range(demos.num_episodes):
                ep = demos.episode(e)
                g = data.create_group(f"demo_{e}")
                g.attrs["num_samples"] = len(ep["actions"])
                g.create_dataset("actions", data=ep["actions"])
                g.create_dataset("rewards", data=ep["rewards"])
                g.create_dataset("dones", data=ep["terminations"].astype(np.int64))
                t = np.arange(len(ep["actions"]), dtype=np.float32)[:, None] * np.float32(
                    demos.metadata["control_dt"]
                )
                g.create_dataset("states", data=np.concatenate([t, ep["qpos"], ep["qvel"]], axis=1))
                g.create_dataset("obs/state", data=ep["obs"])
                g.create_dataset("next_obs/state", data=ep["next_obs"])
                w = g.create_group(_WINJAX)
                for name, arr in _episode_fields(demos, e).items():
                    w.create_dataset(name, data=arr)
    return os.path.abspath(path)


def _dataset(path: str, group, name: str, where: str) -> np.ndarray:
    """``group[name]`` read whole; `DemoError` naming ``where/name`` if it is absent or unreadable."""
    if name not in group:
        raise DemoError(path, f"{where}/{name}", "a dataset", "none (missing)")
    item = group[name]
    if not hasattr(item, "dtype"):
        raise DemoError(path, f"{where}/{name}", "a dataset", f"a {type(item).__name__}")
    if item.dtype.kind not in "biuf":
        raise DemoError(path, f"{where}/{name}", "numbers", f"dtype {item.dtype}")
    try:
        return np.asarray(item[()])
    except Exception as e:  # noqa: BLE001 (h5py raises OSError, KeyError, ... for damaged files)
        raise DemoError(path, f"{where}/{name}", "a readable dataset", f"{type(e).__name__}: {e}") from None


def _demo_groups(path: str, data) -> list[str]:
    names = []
    for k in data:
        if not k.startswith("demo_"):
            continue
        if not k[5:].isdigit():
            raise DemoError(path, f"data/{k}", "groups named demo_<number>", repr(k))
        names.append(k)
    if not names:
        raise DemoError(path, "data/demo_*", "at least one demo group", "none")
    return sorted(names, key=lambda k: int(k[5:]))


def _states_of(path: str, g, k: str) -> tuple[np.ndarray, np.ndarray | None]:
    """A foreign episode's states f32[T+1, 21] and actions f32[T, 7] (or None), their columns checked."""
    where = f"data/{k}"
    if "obs" not in g or "state" not in g["obs"]:
        raise DemoError(path, f"{where}/obs/state", "the 21-number state per step", "none (missing)")
    obs = _dataset(path, g["obs"], "state", f"{where}/obs")
    if obs.ndim != 2 or obs.shape[1] != OBS_COLUMNS or len(obs) < 2:
        raise DemoError(
            path,
            f"{where}/obs/state",
            f"shape (T, {OBS_COLUMNS}), T >= 2 (the paper's state)",
            f"shape {obs.shape}",
        )
    obs = obs.astype(np.float32)
    last = obs[-1]
    if "next_obs" in g and "state" in g["next_obs"]:
        nxt = _dataset(path, g["next_obs"], "state", f"{where}/next_obs")
        if nxt.shape != obs.shape:
            raise DemoError(
                path, f"{where}/next_obs/state", f"shape {obs.shape} (as obs/state)", f"shape {nxt.shape}"
            )
        last = nxt[-1].astype(np.float32)
    actions = None
    if "actions" in g:
        actions = _dataset(path, g, "actions", where)
        if actions.shape != (len(obs), ACT_SIZE):
            raise DemoError(
                path,
                f"{where}/actions",
                f"shape {(len(obs), ACT_SIZE)} (one per state)",
                f"shape {actions.shape}",
            )
        actions = actions.astype(np.float32)
    return np.concatenate([obs, last[None]]), actions


def import_robomimic(path: str, env=None) -> Demos:
    """Reads a robomimic HDF5 file: exactly, if winjax wrote it; else from its states (needs ``env``).

    Every dataset is checked (presence, dtype, columns) before anything is computed from it.
    """
    h5py = _h5py()
    path = str(path)
    if not os.path.isfile(path):
        raise DemoError(path, "file", "an existing HDF5 file", "no such file")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise DemoError(path, "file", "an HDF5 file", f"{type(e).__name__}: {e}") from None
    with f:
        if "data" not in f:
            raise DemoError(path, "data", "a 'data' group (robomimic layout)", "none (missing)")
        data = f["data"]
        names = _demo_groups(path, data)
        if "winjax_metadata" in data.attrs:
            raw = data.attrs["winjax_metadata"]
            meta = parse_metadata(raw if isinstance(raw, (str, bytes)) else repr(raw), path)
            fields = []
            for k in names:
                if _WINJAX not in data[k]:
                    raise DemoError(path, f"data/{k}/{_WINJAX}", "winjax's stored fields", "none (missing)")
                w = data[k][_WINJAX]
                fields.append({n: _dataset(path, w, n, f"data/{k}/{_WINJAX}") for n in w if n in STORED})
            return Demos.create(_from_episode_fields(fields, path), meta, source=path)
        if env is None:
            raise DemoError(
                path,
                "data.attrs.winjax_metadata",
                "winjax metadata (or pass env= to import from states)",
                "none",
            )
        episodes = []
        for k in names:
            states, actions = _states_of(path, data[k], k)
            episodes.append(episode_from_states(env, states, actions=actions, source=f"{path}:data/{k}"))
        return Demos.create(
            concat_episodes(episodes),
            make_metadata(env, "robomimic", replayable=False, imported_from=path),
            source=path,
        )


# -- Minari ---------------------------------------------------------------------------------------


def export_minari(demos: Demos, folder: str, dataset_id: str = "winjax/window/demos-v0") -> str:
    """Writes ``demos`` as a Minari dataset in ``folder`` (which must not exist yet); returns it.

    The folder is built beside its destination and renamed into place when complete.
    """
    import gymnasium as gym
    import minari
    from minari.data_collector import EpisodeBuffer
    from minari.dataset.minari_storage import MinariStorage

    folder = os.path.abspath(folder)
    if os.path.exists(folder):
        raise FileExistsError(f"{folder}: a Minari dataset folder must not exist yet")
    parent = os.path.dirname(folder)
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=f".{os.path.basename(folder)}.", suffix=".tmp", dir=parent)
    try:
        storage = MinariStorage.new(
            os.path.join(tmp, "data"),
            observation_space=gym.spaces.Box(-np.inf, np.inf, (21,), np.float32),
            action_space=gym.spaces.Box(-1.0, 1.0, (7,), np.float32),
            data_format="hdf5",
        )
        buffers = []
        for e in range(demos.num_episodes):
            ep = demos.episode(e)
            infos = {name: arr for name, arr in _episode_fields(demos, e).items()}
            infos = {k: (v[None] if FIELD_BY_NAME[k].rows == "episode" else v) for k, v in infos.items()}
            buffers.append(
                EpisodeBuffer(
                    id=e,
                    seed=int(ep["seeds"]) if int(ep["seeds"]) >= 0 else None,
                    observations=demos.states(e),
                    actions=ep["actions"],
                    rewards=ep["rewards"],
                    terminations=ep["terminations"],
                    truncations=ep["truncations"],
                    infos=infos,
                )
            )
        storage.update_episodes(buffers)
        storage.update_metadata(
            {
                "dataset_id": dataset_id,
                "minari_version": minari.__version__,
                "algorithm_name": demos.metadata["source"],
                "winjax": json.dumps(demos.metadata, sort_keys=True),
            }
        )
        os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder


def import_minari(folder: str) -> Demos:
    """Reads a Minari dataset folder that winjax wrote (winjax's fields in the episodes' infos)."""
    from minari.dataset.minari_storage import MinariStorage

    folder = str(folder)
    data = os.path.join(folder, "data")
    try:
        storage = MinariStorage.read(data)
        meta = storage.metadata
    except Exception as e:  # noqa: BLE001 (minari raises ValueError, OSError, KeyError, ...)
        raise DemoError(folder, "data", "a Minari dataset", f"{type(e).__name__}: {e}") from None
    if "winjax" not in meta:
        raise DemoError(folder, "metadata.winjax", "winjax metadata (a dataset winjax exported)", "none")
    fields = []
    for ep in storage.get_episodes(range(storage.total_episodes)):
        infos = ep.get("infos") or {}
        f = {
            k: (
                np.asarray(v)[0]
                if k in FIELD_BY_NAME and FIELD_BY_NAME[k].rows == "episode"
                else np.asarray(v)
            )
            for k, v in infos.items()
        }
        if "actions" in f and not np.array_equal(f["actions"], ep["actions"]):
            raise DemoError(
                folder, "actions", "the episode's actions equal to its infos' copy", "different arrays"
            )
        fields.append(f)
    return Demos.create(_from_episode_fields(fields, folder), json.loads(meta["winjax"]), source=folder)


# -- CSV of 21-number states ----------------------------------------------------------------------


def export_csv(demos: Demos, path: str, episode: int = 0) -> str:
    """Writes one episode's states s_0..s_T as a 21-column CSV with a header (atomically)."""
    header = ",".join(
        [f"q{j + 1}" for j in range(7)]
        + ["wx", "wy", "wz", "wqw", "wqx", "wqy", "wqz", "tx", "ty", "tz", "tqw", "tqx", "tqy", "tqz"]
    )
    with atomic_path(path, ".csv") as tmp:
        np.savetxt(tmp, demos.states(episode), delimiter=",", header=header, comments="", fmt="%.9g")
    return os.path.abspath(path)


def import_csv(path: str, env, max_rows: int = 1_000_000) -> Demos:
    """Reads a CSV log of 21-number states at the env's control rate (see the module doc)."""
    path = str(path)
    if not os.path.isfile(path):
        raise DemoError(path, "file", "an existing CSV file", "no such file")
    with open(path, encoding="utf-8", errors="replace") as f:
        first = f.readline()
    skip = 1 if any(c.isalpha() for c in first.replace("e", "").replace("E", "")) else 0
    try:
        rows = np.loadtxt(
            path, delimiter=",", skiprows=skip, ndmin=2, max_rows=max_rows + 1, dtype=np.float64
        )
    except ValueError as e:
        raise DemoError(path, "rows", "21 comma-separated numbers per line", str(e)) from None
    if len(rows) > max_rows:
        raise DemoError(path, "rows", f"at most {max_rows} rows", "more")
    if rows.shape[1] != 21:
        raise DemoError(path, "columns", "21 columns (the paper's state)", f"{rows.shape[1]} columns")
    ep = episode_from_states(env, rows.astype(np.float32), source=path)
    return Demos.create(
        concat_episodes([ep]),
        make_metadata(env, "csv", replayable=False, imported_from=os.path.basename(path)),
        source=path,
    )


def episode_from_states(env, states: np.ndarray, actions=None, source: str = "<states>") -> dict:
    """An episode dict from states f32[T+1, 21] alone, by the task rules (non-replayable).

    The pickup state is the first whose tool face is within ``pickup_threshold`` of the window's
    grasp point; the installation state the first after it within the installation tolerances; the
    episode is cut there. Velocities are finite differences (``mj_differentiatePos``); actions, if
    not given, the joint changes / max_delta, clipped to [-1, 1]; joint targets the next angles.
    """
    states = np.asarray(states, np.float32)
    if states.ndim != 2 or states.shape[1] != OBS_SIZE:
        raise DemoError(
            source, "states", f"shape (T + 1, {OBS_SIZE}) (the paper's state)", f"shape {states.shape}"
        )
    if not np.all(np.isfinite(states)):
        bad = np.argwhere(~np.isfinite(states))[0]
        raise DemoError(
            source, "states", "finite values", f"{states[tuple(bad)]} at row {bad[0]}, column {bad[1]}"
        )
    if len(states) < 3:
        raise DemoError(
            source, "states", "at least 3 states (initial, pickup, installation)", f"{len(states)}"
        )
    cfg, scene = env.config, env.scene
    m = scene.mj_model
    d = mujoco.MjData(m)
    ids = scene.ids
    half_z = scene.config.window_size[2] / 2
    pick = inst = -1
    for k, s in enumerate(states):
        d.qpos[np.array(ids.arm_qpos)] = s[ARM_Q]
        d.qpos[ids.window_qpos : ids.window_qpos + 7] = s[WINDOW_Q]
        mujoco.mj_kinematics(m, d)
        rw = d.xmat[ids.window_body].reshape(3, 3)
        grasp = s[7:10] + rw[:, 2] * half_z
        if pick < 0 and np.linalg.norm(d.site_xpos[ids.ee_site] - grasp) < cfg.pickup_threshold and k > 0:
            pick = k
        elif pick > 0 and k > pick:
            pos_err = np.linalg.norm(s[7:10] - s[14:17])
            if pos_err < cfg.install_pos_tol and _panel_angle(s[10:14], s[17:21]) < cfg.install_rot_tol:
                inst = k
                break
    if pick < 0:
        raise DemoError(
            source, "states", "a pickup (tool face within pickup_threshold of the grasp point)", "none"
        )
    if inst < 0:
        raise DemoError(source, "states", "an installation after the pickup (window at the target)", "none")
    states = states[: inst + 1]
    t = inst
    max_delta = np.asarray(env.consts.max_delta, np.float32)
    dq = np.diff(states[:, ARM_Q], axis=0)
    if actions is None:
        actions = np.clip(dq / max_delta, -1.0, 1.0).astype(np.float32)
    actions = np.asarray(actions, np.float32)[:t]
    rewards = np.full(t, cfg.step_penalty, np.float32)
    rewards[pick - 1] = cfg.pickup_reward
    rewards[inst - 1] = cfg.install_reward
    qpos = states[:, :14].astype(np.float64)
    qvel = np.zeros((t + 1, m.nv), np.float32)
    dt = cfg.scene.control_dt
    v = np.zeros(m.nv)
    for k in range(t):
        mujoco.mj_differentiatePos(m, v, dt, qpos[k], qpos[k + 1])
        qvel[k + 1] = v
    marker = np.zeros((t, 3), np.float32)
    mquat = np.tile(np.array([1, 0, 0, 0], np.float32), (t, 1))
    mocap_pos = np.asarray(m.key_mpos[0], np.float32).reshape(m.nmocap, 3).copy()
    mocap_quat = np.asarray(m.key_mquat[0], np.float32).reshape(m.nmocap, 4).copy()
    mocap_pos[ids.target_mocap] = states[0, 14:17]
    mocap_quat[ids.target_mocap] = states[0, 17:21] / np.linalg.norm(states[0, 17:21])
    term = np.zeros(t, bool)
    term[-1] = True
    return dict(
        obs=states[:-1],
        actions=actions,
        ctrl=states[1:, ARM_Q].copy(),
        qvel=qvel[:-1],
        marker_pos=marker,
        marker_quat=mquat,
        rewards=rewards,
        terminations=term,
        truncations=np.zeros(t, bool),
        key_states=np.array([0, pick, inst], np.int64),
        init_ctrl=states[0, ARM_Q].copy(),
        init_eq_active=np.zeros(m.neq, bool),
        init_mocap_pos=mocap_pos,
        init_mocap_quat=mocap_quat,
        final_qpos=states[-1, :14].copy(),
        final_qvel=qvel[-1],
        seeds=np.int64(-1),
        bind_steps=np.int64(-1),
    )


def _panel_angle(qw, qt) -> float:
    """Rotation angle between two box orientations up to the panel's half-turn symmetries."""
    a, b = np.asarray(qw, float), np.asarray(qt, float)
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    res = np.zeros(4)
    conj = np.zeros(4)
    mujoco.mju_negQuat(conj, b)
    mujoco.mju_mulQuat(res, conj, a)
    return float(2.0 * np.arccos(np.clip(np.max(np.abs(res)), 0.0, 1.0)))


__all__ = [
    "episode_from_states",
    "export_csv",
    "export_minari",
    "export_robomimic",
    "import_csv",
    "import_minari",
    "import_robomimic",
]
