"""The demonstration set: its arrays, their shapes and dtypes, and the checks every reader and writer runs.

A set holds E episodes concatenated along time, N = sum of their lengths T_e. Row t of a *step* array
is the control step from state s_t (episode ``e``'s rows are ``offsets[e]:offsets[e+1]``); *episode*
arrays have one row per episode. States within an episode are numbered 0..T_e (s_T is the terminal
state), and the key states (initial, pickup, installation) are given by those numbers.

Fields marked *derived* are not stored in a file: they follow exactly from stored ones and are rebuilt
on load (the env's state is float32, so nothing is lost). The observation is the paper's 21 numbers:
7 joint angles, the window's position and wxyz quaternion, the target's position and quaternion.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

SCHEMA_VERSION = 1
OBS_SIZE = 21
ACT_SIZE = 7
KEY_NAMES = ("initial", "pickup", "installation")


class DemoError(ValueError):
    """Bad demonstration data: names the file, the field, what was expected and what was found."""

    def __init__(self, source: str, field: str, expected: str, found: str):
        # One line whatever a library's message held: the CLI prints it as the whole error.
        expected, found = " ".join(str(expected).split()), " ".join(str(found).split())
        self.source, self.field, self.expected, self.found = str(source), field, expected, found
        super().__init__(f"{source}: field '{field}': expected {expected}, found {found}")


@dataclasses.dataclass(frozen=True)
class Field:
    """One array of the set: ``rows`` is "step" (N), "episode" (E) or "offsets" (E + 1)."""

    name: str
    dtype: str  # "f4", "i8" or "bool"
    rows: str
    shape: tuple  # trailing shape; "nq", "nv", "neq", "nmocap" stand for the model's sizes
    doc: str
    derived: bool = False


FIELDS: tuple[Field, ...] = (
    Field("offsets", "i8", "offsets", (), "episode e is rows offsets[e]:offsets[e+1]; offsets[0] = 0"),
    Field("obs", "f4", "step", (OBS_SIZE,), "s_t, the paper's 21 numbers"),
    Field("next_obs", "f4", "step", (OBS_SIZE,), "s_{t+1}", derived=True),
    Field("actions", "f4", "step", (ACT_SIZE,), "env action in [-1, 1]: joint-target change / max_delta"),
    Field(
        "joint_deltas", "f4", "step", (ACT_SIZE,), "measured joint angles q_{t+1} - q_t [rad]", derived=True
    ),
    Field("ctrl", "f4", "step", (ACT_SIZE,), "joint targets commanded at step t (after the action) [rad]"),
    Field("qpos", "f4", "step", ("nq",), "generalised positions of s_t", derived=True),
    Field("qvel", "f4", "step", ("nv",), "generalised velocities of s_t"),
    Field("marker_pos", "f4", "step", (3,), "teleoperation marker position at step t [m]"),
    Field("marker_quat", "f4", "step", (4,), "teleoperation marker orientation at step t (wxyz)"),
    Field("rewards", "f4", "step", (), "task reward of step t (the env's)"),
    Field("terminations", "bool", "step", (), "the episode ended at step t by installation or collision"),
    Field("truncations", "bool", "step", (), "the episode was cut at step t (time limit)"),
    Field("key_states", "i8", "episode", (3,), "state numbers of the initial, pickup, installation states"),
    Field("init_ctrl", "f4", "episode", (ACT_SIZE,), "joint targets of s_0"),
    Field("init_eq_active", "bool", "episode", ("neq",), "equality constraints (grasp welds) of s_0"),
    Field("init_mocap_pos", "f4", "episode", ("nmocap", 3), "mocap positions of s_0 (target, marker)"),
    Field("init_mocap_quat", "f4", "episode", ("nmocap", 4), "mocap orientations of s_0"),
    Field("final_qpos", "f4", "episode", ("nq",), "generalised positions of the terminal state s_T"),
    Field("final_qvel", "f4", "episode", ("nv",), "generalised velocities of s_T"),
    Field("seeds", "i8", "episode", (), "seed of the start state / expert, -1 if none"),
    Field("bind_steps", "i8", "episode", (), "step at which the marker bound to the tool, -1 if none"),
)
FIELD_BY_NAME = {f.name: f for f in FIELDS}
STORED = tuple(f.name for f in FIELDS if not f.derived)
# Model sizes of the default scene: 7 arm joints + a free joint; target and marker; two welds.
MODEL_SIZES = {"nq": 14, "nv": 13, "neq": 2, "nmocap": 2}
ARM_Q = slice(0, 7)
WINDOW_Q = slice(7, 14)


@dataclasses.dataclass(frozen=True, eq=False)
class Demos:
    """A demonstration set in host memory (numpy). Construct with `Demos.create` to check it.

    ``metadata`` is JSON-serialisable: schema_version, source ("human", "scripted", "csv", ...),
    scene (the SceneConfig as a dict) and scene_hash, env (EnvConfig fields), control_dt,
    recorder_version, date, and free notes.
    """

    arrays: dict[str, np.ndarray]
    metadata: dict[str, Any]

    def __getattr__(self, name):
        arrays = self.__dict__.get("arrays")
        if arrays is not None and name in arrays:
            return arrays[name]
        raise AttributeError(name)

    @classmethod
    def create(cls, arrays: dict, metadata: dict, source: str = "<memory>") -> Demos:
        """Fills the derived fields, checks everything, and returns the set (or raises `DemoError`)."""
        stored = {k: np.asarray(v) for k, v in arrays.items() if k in STORED}
        full = with_derived(stored, source)
        check_arrays(full, source)
        check_metadata(metadata, source)
        return cls(arrays=full, metadata=dict(metadata))

    @property
    def num_episodes(self) -> int:
        return len(self.arrays["offsets"]) - 1

    @property
    def lengths(self) -> np.ndarray:
        return np.diff(self.arrays["offsets"])

    def episode(self, e: int) -> dict[str, np.ndarray]:
        """Episode ``e``'s arrays (step arrays sliced, episode arrays indexed)."""
        if not 0 <= e < self.num_episodes:
            raise IndexError(f"episode {e} of a set of {self.num_episodes}")
        lo, hi = self.arrays["offsets"][e], self.arrays["offsets"][e + 1]
        out = {}
        for f in FIELDS:
            if f.rows == "step":
                out[f.name] = self.arrays[f.name][lo:hi]
            elif f.rows == "episode":
                out[f.name] = self.arrays[f.name][e]
        return out

    def states(self, e: int) -> np.ndarray:
        """f32[T_e + 1, 21]: the observations s_0..s_T of episode ``e``."""
        ep = self.episode(e)
        return np.concatenate([ep["obs"], ep["next_obs"][-1:]])

    def select(self, episodes) -> Demos:
        """A new set of the given episodes (in that order)."""
        parts = [self.episode(int(e)) for e in episodes]
        return Demos.create(concat_episodes(parts), self.metadata)


def concat_episodes(episodes: list[dict]) -> dict[str, np.ndarray]:
    """Stacks per-episode dicts (as `Demos.episode` returns) into set arrays with offsets."""
    if not episodes:
        raise ValueError("no episodes to put in a demonstration set")
    out = {}
    for f in FIELDS:
        if f.rows == "step" and f.name in episodes[0]:
            out[f.name] = np.concatenate([np.asarray(ep[f.name]) for ep in episodes])
        elif f.rows == "episode" and f.name in episodes[0]:
            out[f.name] = np.stack([np.asarray(ep[f.name]) for ep in episodes])
    lengths = [len(ep["actions"]) for ep in episodes]
    out["offsets"] = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    return out


def final_obs(arrays: dict) -> np.ndarray:
    """f32[E, 21]: the terminal observation of each episode (from final_qpos and the target mocap)."""
    target = arrays["init_mocap_pos"][:, 0], arrays["init_mocap_quat"][:, 0]
    q = arrays["final_qpos"]
    return np.concatenate([q[:, ARM_Q], q[:, WINDOW_Q], target[0], target[1]], axis=1).astype(np.float32)


def with_derived(stored: dict, source: str) -> dict[str, np.ndarray]:
    """Adds next_obs, qpos and joint_deltas to the stored arrays (after a first check of what they need)."""
    missing = [n for n in STORED if n not in stored]
    if missing:
        raise DemoError(source, missing[0], "a stored array", "none (missing)")
    check_arrays(stored, source, names=STORED)
    out = dict(stored)
    obs, offsets = stored["obs"], stored["offsets"]
    fin = final_obs(stored)
    nxt = np.empty_like(obs)
    nxt[:-1] = obs[1:]
    last = offsets[1:] - 1
    nxt[last] = fin
    out["next_obs"] = nxt
    out["qpos"] = np.ascontiguousarray(obs[:, :14])
    out["joint_deltas"] = (nxt[:, ARM_Q] - obs[:, ARM_Q]).astype(np.float32)
    return out


def _dims(f: Field, sizes: dict) -> tuple:
    return tuple(sizes[d] if isinstance(d, str) else d for d in f.shape)


def check_arrays(arrays: dict, source: str, names=None, sizes=None) -> None:
    """Checks presence, dtype, shape, finiteness and the episode structure; raises `DemoError`."""
    sizes = MODEL_SIZES if sizes is None else sizes
    names = [f.name for f in FIELDS] if names is None else list(names)
    off = arrays.get("offsets")
    if off is None:
        raise DemoError(source, "offsets", "an int64 array of E + 1 episode offsets", "none (missing)")
    _check_dtype(source, FIELD_BY_NAME["offsets"], off)
    if off.ndim != 1 or len(off) < 2:
        raise DemoError(source, "offsets", "shape (E + 1,) with E >= 1", f"shape {off.shape}")
    lengths = np.diff(off)
    if off[0] != 0:
        raise DemoError(source, "offsets", "offsets[0] == 0", f"offsets[0] == {off[0]}")
    if np.any(lengths < 2):
        e = int(np.argmax(lengths < 2))
        raise DemoError(
            source,
            "offsets",
            "every episode >= 2 steps (pickup and installation are distinct states)",
            f"episode {e} with {lengths[e]} step(s)",
        )
    n, num_ep = int(off[-1]), len(off) - 1
    for name in names:
        if name == "offsets":
            continue
        f = FIELD_BY_NAME[name]
        a = arrays.get(name)
        if a is None:
            raise DemoError(source, name, f"an array ({f.doc})", "none (missing)")
        _check_dtype(source, f, a)
        rows = n if f.rows == "step" else num_ep
        want = (rows,) + _dims(f, sizes)
        if a.shape != want:
            raise DemoError(source, name, f"shape {want} ({f.rows} rows)", f"shape {a.shape}")
        if f.dtype == "f4" and not np.all(np.isfinite(a)):
            bad = np.argwhere(~np.isfinite(a))[0]
            raise DemoError(
                source, name, "finite values", f"{a[tuple(bad)]} at index {tuple(int(i) for i in bad)}"
            )
    if "actions" in names:
        a = arrays["actions"]
        if np.any(np.abs(a) > 1.0):
            bad = np.argwhere(np.abs(a) > 1.0)[0]
            raise DemoError(
                source, "actions", "values in [-1, 1]", f"{a[tuple(bad)]} at row {bad[0]}, joint {bad[1]}"
            )
    if "key_states" in names:
        _check_keys(arrays["key_states"], lengths, source)
    if "terminations" in names and "truncations" in names:
        ends = arrays["terminations"] | arrays["truncations"]
        inside = np.ones(n, bool)
        inside[off[1:] - 1] = False
        if np.any(ends & inside):
            row = int(np.argmax(ends & inside))
            raise DemoError(
                source, "terminations", "episode ends only at an episode's last row", f"an end at row {row}"
            )
    for name in ("init_mocap_quat", "marker_quat"):
        if name in names:
            norms = np.linalg.norm(arrays[name], axis=-1)
            if np.any(np.abs(norms - 1.0) > 1e-3):
                raise DemoError(
                    source,
                    name,
                    "unit quaternions",
                    f"a norm of {norms.flat[np.argmax(np.abs(norms - 1).ravel())]:.4g}",
                )


def _check_dtype(source, f: Field, a) -> None:
    ok = {"f4": a.dtype == np.float32, "i8": a.dtype.kind in "iu", "bool": a.dtype == np.bool_}[f.dtype]
    if not ok:
        want = {"f4": "float32", "i8": "an integer dtype", "bool": "bool"}[f.dtype]
        raise DemoError(source, f.name, f"dtype {want}", f"dtype {a.dtype}")


def _check_keys(keys: np.ndarray, lengths: np.ndarray, source: str) -> None:
    for e, ((k0, kp, ki), t) in enumerate(zip(keys, lengths, strict=True)):
        if k0 != 0:
            raise DemoError(source, "key_states", f"episode {e}: initial state 0", f"{k0}")
        if not 0 < kp < ki:
            raise DemoError(
                source,
                "key_states",
                f"episode {e}: 0 < pickup < installation",
                f"pickup {kp}, installation {ki}",
            )
        if ki != t:
            raise DemoError(
                source, "key_states", f"episode {e}: installation = the terminal state {t}", f"{ki}"
            )


REQUIRED_METADATA = {
    "schema_version": int,
    "source": str,
    "scene_hash": str,
    "scene": dict,
    "control_dt": float,
    "recorder_version": str,
    "date": str,
    "env": dict,
}


def check_metadata(meta: Any, source: str) -> None:
    if not isinstance(meta, dict):
        raise DemoError(source, "metadata", "a JSON object", type(meta).__name__)
    for key, typ in REQUIRED_METADATA.items():
        if key not in meta:
            raise DemoError(source, f"metadata.{key}", f"a {typ.__name__}", "none (missing)")
        v = meta[key]
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) if typ is float else isinstance(v, typ)
        if typ is int and isinstance(v, bool):
            ok = False
        if not ok:
            raise DemoError(source, f"metadata.{key}", f"a {typ.__name__}", f"{type(v).__name__} {v!r:.60}")
    if meta["schema_version"] != SCHEMA_VERSION:
        raise DemoError(source, "metadata.schema_version", f"{SCHEMA_VERSION}", f"{meta['schema_version']}")
    if not (math.isfinite(meta["control_dt"]) and meta["control_dt"] > 0):
        raise DemoError(source, "metadata.control_dt", "a positive period [s]", f"{meta['control_dt']}")


RECORDER_VERSION = "winjax-demos 1"


def make_metadata(env, source: str, **notes) -> dict[str, Any]:
    """The metadata of a set recorded on ``env`` (a `winjax.env.Env`): scene, its hash, env config."""
    import datetime

    env_cfg = dataclasses.asdict(env.config)
    scene_cfg = env_cfg.pop("scene")
    return {
        "schema_version": SCHEMA_VERSION,
        "source": source,
        "scene": scene_cfg,
        "scene_hash": env.scene.config_hash,
        "control_dt": float(env.config.scene.control_dt),
        "recorder_version": RECORDER_VERSION,
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "env": env_cfg,
        **notes,
    }
