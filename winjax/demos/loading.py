"""One way in for demonstrations: every caller and every file goes through the same checks.

`load_demos` is what ``winjax train --demos``, the convergence benchmark and the notebooks use;
`check_demos`, its first half, is what ``winjax demos check`` uses. A path is one of:

- a recorded set (`winjax.demos.io`): read with the size, archive, array and metadata checks, its
  metadata checked against the scene it claims (`winjax.demos.io.check_scene`), then replayed by
  the validator (`winjax.demos.validate`) on the task settings it was recorded with;
- a folder of them: the files its ``manifest.json`` lists, each checked against its sha256, or,
  without a manifest, every ``*.npz`` in it in name order. The files must share the task settings
  (they become one set);
- an ``.npz`` of the `winjax.ppo.demo.DemoSet` fields themselves (rows already preprocessed): its
  arrays are checked, but it holds no states to replay, so it is used only when unvalidated demos
  are allowed.

Every problem raises `DemoError` (file, field, what was expected, what was found) before anything
is trained or written; a demonstration the validator calls unusable is refused with its reasons
unless ``allow_unvalidated``, which skips the replay.
"""

from __future__ import annotations

import dataclasses
import functools
import glob
import math
import os

import numpy as np

from winjax.demos.bundled import MANIFEST, bundled_paths
from winjax.demos.io import METADATA_KEY, check_scene, npz_members, read_npz
from winjax.demos.io import load_demos as read_demos
from winjax.demos.schema import ACT_SIZE, DemoError, Demos, concat_episodes

DEMOSET_FIELDS = ("obs", "action", "reward", "value", "log_prob", "next_obs", "mask")
# The EnvConfig fields that decide what a replayed step does and what it earns; the others (start
# randomisation, backend, horizon, observation) do not change a replay from stored states.
TASK_FIELDS = (
    "action_scale",
    "pickup_threshold",
    "install_pos_tol",
    "install_rot_tol",
    "collision_margin",
    "pickup_reward",
    "install_reward",
    "collision_reward",
    "step_penalty",
    "shaping_ee_to_window",
    "shaping_window_to_target",
    "shaping_window_rotation",
)
REPLAY_MAX_STEPS = 20_000  # above every bundled demonstration, so replays never truncate
UNVALIDATED_HINT = "--allow-unvalidated (allow_unvalidated=True) takes it as it is"


@dataclasses.dataclass(frozen=True)
class CheckedDemos:
    """A recorded set that passed the file checks, and what the validator found.

    Attributes:
        demos: every episode of every file, in order, as one set.
        sources: per episode, the file it came from and its number in that file.
        reports: per episode, the validator's `EpisodeReport` (None: not validated).
    """

    demos: Demos
    sources: tuple[tuple[str, int], ...]
    reports: tuple | None

    def unusable(self) -> list[tuple[str, int, tuple[str, ...]]]:
        """(file, episode, problems) of each episode the validator calls unusable."""
        if self.reports is None:
            return []
        return [(*src, r.problems) for src, r in zip(self.sources, self.reports, strict=True) if not r.usable]


def demo_files(path: str) -> list[str]:
    """The files ``path`` names: itself, the files of a folder's manifest (checksums checked), or
    every ``*.npz`` of a folder without one."""
    path = str(path)
    if os.path.isfile(path):
        return [path]
    if not os.path.isdir(path):
        raise DemoError(
            path, "file", "an .npz demonstration file or a folder of them", "no such file or folder"
        )
    if os.path.exists(os.path.join(path, MANIFEST)):
        return bundled_paths(path, verify=True)
    files = sorted(glob.glob(os.path.join(glob.escape(path), "*.npz")))
    if not files:
        raise DemoError(path, "file", f"a folder holding .npz demonstration files (or a {MANIFEST})", "none")
    return files


def is_demo_set_file(path: str) -> bool:
    """Whether ``path`` is an archive of `DemoSet` fields rather than a recorded set."""
    members = npz_members(path)
    return METADATA_KEY not in members and "offsets" not in members and bool(members & set(DEMOSET_FIELDS))


def replay_config(demos: Demos, scene_config, source: str):
    """The `EnvConfig` a set replays on: C MuJoCo, one thread, ``scene_config``, and the task settings
    its metadata records (an older file lacking one gets the default)."""
    from winjax.env import EnvConfig

    claimed = demos.metadata["env"]
    task = {}
    for name in TASK_FIELDS:
        if name not in claimed:
            continue
        v = claimed[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise DemoError(source, f"metadata.env.{name}", "a finite number", f"{v!r:.60}")
        task[name] = float(v)
    horizon = max(REPLAY_MAX_STEPS, int(demos.lengths.max()) + 1)
    try:
        return EnvConfig(
            backend="c", nthread=1, observation="paper", max_steps=horizon, scene=scene_config, **task
        )
    except ValueError as e:
        raise DemoError(source, "metadata.env", "task settings EnvConfig accepts", str(e)) from None


def check_claims(demos: Demos, env, source: str) -> None:
    """Raises `DemoError` unless the set's metadata describes ``env``'s scene and task settings a
    replay can use (what every reader that hands demonstrations on checks)."""
    check_scene(demos, env, source)
    replay_config(demos, env.config.scene, source)


@functools.lru_cache(maxsize=4)
def replay_env(config):
    """The env of ``config`` (a `replay_config`), made once: the replay's compiled scan is cached per
    env (`winjax.demos.replay`), so a second check on the same settings costs only the replay."""
    from winjax.env import make_env

    return make_env(config)


def _same_task(first: Demos, first_path: str, other: Demos, other_path: str) -> None:
    """Files of one folder become one set, replayed on one env: their task settings must agree."""
    a, b = first.metadata, other.metadata
    pairs = [(f"metadata.env.{k}", a["env"].get(k), b["env"].get(k)) for k in TASK_FIELDS]
    pairs.append(("metadata.replayable", a.get("replayable", True), b.get("replayable", True)))
    for field, want, found in pairs:
        if want != found:
            raise DemoError(other_path, field, f"{want!r} (as in {first_path})", f"{found!r}")


def _not_replayable(path: str) -> DemoError:
    return DemoError(
        path,
        "file",
        f"a recorded demonstration set, which the validator can replay ({UNVALIDATED_HINT})",
        f"DemoSet rows ({', '.join(DEMOSET_FIELDS)})",
    )


def check_demos(path: str, env, *, validate: bool = True, state_tol: float = 1e-4) -> CheckedDemos:
    """Reads every file of ``path`` with every check, against ``env``'s scene, and (with ``validate``)
    replays them; raises `DemoError` for a file that is malformed or claims another scene.

    Unusable episodes are reported in the result, not raised (`load_demos` refuses them).
    """
    from winjax.demos.validate import validate as run_validator

    files = demo_files(path)
    sets, sources = [], []
    for f in files:
        if is_demo_set_file(f):
            read_demo_set(f, None)  # a malformed one is refused for what is wrong with it
            raise _not_replayable(f)
        demos = read_demos(f)
        check_claims(demos, env, f)
        if sets:
            _same_task(sets[0], files[0], demos, f)
        sets.append(demos)
        sources += [(f, e) for e in range(demos.num_episodes)]
    if len(sets) == 1:
        demos = sets[0]
    else:
        episodes = [s.episode(e) for s in sets for e in range(s.num_episodes)]
        demos = Demos.create(concat_episodes(episodes), sets[0].metadata, source=str(path))
    reports = None
    if validate:
        # A C MuJoCo replay (`winjax.demos.replay`) runs on the host device, also under a GPU.
        on = replay_env(replay_config(demos, env.config.scene, files[0]))
        reports = tuple(run_validator(on, demos, state_tol=state_tol, source=files[0]))
    return CheckedDemos(demos=demos, sources=tuple(sources), reports=reports)


def require_usable(checked: CheckedDemos) -> None:
    """Raises `DemoError` for the first episode the validator calls unusable, with its reasons."""
    bad = checked.unusable()
    if bad:
        f, e, problems = bad[0]
        more = f" (and {len(bad) - 1} more unusable episode(s))" if len(bad) > 1 else ""
        raise DemoError(
            f,
            f"episode {e}",
            f"a demonstration the validator calls usable (winjax demos check shows why; {UNVALIDATED_HINT})",
            "; ".join(problems) + more,
        )


def read_demo_set(path: str, env, strategies=()):
    """An ``.npz`` of `DemoSet` fields, checked (against ``env``'s observation size, unless None), as
    a `DemoSet` of jax arrays (host arrays fail where the learner indexes them with traced values)."""
    import jax.numpy as jnp

    from winjax.ppo.demo import DemoSet

    arrays = read_npz(path, DEMOSET_FIELDS)
    for name in DEMOSET_FIELDS:
        if name not in arrays:
            raise DemoError(path, name, "an array of the DemoSet rows", "none (missing)")
    mask = arrays["mask"]
    if mask.dtype != np.bool_:
        raise DemoError(path, "mask", "dtype bool", f"dtype {mask.dtype}")
    if mask.ndim != 2 or 0 in mask.shape:
        raise DemoError(path, "mask", "shape (D, T), D and T >= 1", f"shape {mask.shape}")
    d, t = mask.shape
    obs_size = env.observation_size if env is not None else arrays["obs"].shape[-1]
    want = {
        "obs": (d, t, obs_size),
        "next_obs": (d, t, obs_size),
        "action": (d, t, ACT_SIZE),
        "reward": (d, t),
        "value": (d, t),
        "log_prob": (d, t),
    }
    for name, shape in want.items():
        a = arrays[name]
        if a.dtype != np.float32:
            raise DemoError(path, name, "dtype float32", f"dtype {a.dtype}")
        if a.shape != shape:
            raise DemoError(
                path, name, f"shape {shape} (the env's observation and action sizes)", f"shape {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            bad = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
            raise DemoError(path, name, "finite values", f"{a[bad]} at index {bad}")
    act = arrays["action"]
    if np.any(np.abs(act) > 1.0):
        bad = tuple(int(i) for i in np.argwhere(np.abs(act) > 1.0)[0])
        raise DemoError(path, "action", "values in [-1, 1]", f"{act[bad]} at index {bad}")
    prefix = np.cumsum(~mask, axis=1) == 0
    if not mask[:, 0].all() or np.any(mask & ~prefix):
        raise DemoError(
            path, "mask", "valid rows first, at least one per demonstration", "a gap or an empty demo"
        )
    if "reset" in tuple(strategies):
        raise DemoError(
            path,
            "starts",
            "simulator states for the reset strategy (a recorded set has them)",
            "DemoSet rows only",
        )
    return DemoSet(**{k: jnp.asarray(v) for k, v in arrays.items()})


def retimed(checked: CheckedDemos, env, max_action: float):
    """A checked, usable set (`check_demos`) replayed at up to ``max_action`` of the arm's speed limit
    (`winjax.demos.retime.retime`) on the C MuJoCo env of its own task settings and ``env``'s scene:
    ``(demos, RetimeInfo)``."""
    import jax

    from winjax.demos.retime import retime

    source = checked.sources[0][0]
    config = replay_config(checked.demos, env.config.scene, source)
    # The replay steps C MuJoCo, whose callbacks read their buffers on the host, also where a GPU is the default.
    with jax.default_device(jax.devices("cpu")[0]):
        return retime(replay_env(config), checked.demos, max_action)


def load_demos(path: str, env, ppo, hp, *, allow_unvalidated: bool = False, retime: float = 0.0):
    """Demonstrations for training: the learner's `winjax.ppo.demo.DemoSet` from a file or folder.

    Every file is checked (see the module doc) and, unless ``allow_unvalidated``, replayed by the
    validator; an unusable demonstration raises `DemoError` with the validator's reasons. Recorded
    sets go through the paper's preprocessing (`winjax.demos.preprocess.to_demo_set`) into
    ``ppo.demo_slot`` rows per demonstration, with the training env's own observations and, for the
    ``reset`` strategy, their simulator states.

    Args:
        path: a recorded ``.npz``, a folder of them, or an ``.npz`` of DemoSet fields.
        env: the training env (its scene is the one the demonstrations must have been recorded on).
        ppo: the `PPOConfig` (``demo_slot`` rows per demonstration, ``demo_strategies``).
        hp: the `HParams` (``gamma`` of the stored values).
        allow_unvalidated: skip the replay (and accept DemoSet-field files, which cannot be replayed).
        retime: > 0 replays the recorded sets at up to this fraction of the arm's speed limit first
            (`winjax.demos.retime`: the person's joint-target path in a few hundred steps); 0 uses
            them as recorded.
    """
    from winjax.demos.preprocess import to_demo_set

    if ppo.demo_slot == 0:
        raise ValueError("demonstrations need a demo slot: set PPOConfig.demo_slot (ppo.demo_slot=ROWS) > 0")
    path = str(path)
    if os.path.isfile(path) and is_demo_set_file(path):
        if retime:
            raise DemoError(path, "actions", "a recorded set to retime", "DemoSet rows only")
        demo_set = read_demo_set(path, env, ppo.demo_strategies)
        if not allow_unvalidated:
            raise _not_replayable(path)
        return demo_set
    checked = check_demos(path, env, validate=not allow_unvalidated)
    require_usable(checked)
    demos = checked.demos
    if retime:
        demos, _ = retimed(checked, env, retime)
    # The actions are fractions of the joints' speed limits: the same numbers must move the training
    # env's joints by as much as they moved the recording's.
    recorded = float(demos.metadata["env"].get("action_scale", 1.0))
    if not math.isclose(recorded, env.config.action_scale, rel_tol=1e-9):
        raise DemoError(
            checked.sources[0][0],
            "metadata.env.action_scale",
            f"{env.config.action_scale!r} (the training env's)",
            f"{recorded!r}",
        )
    demo_set, _ = to_demo_set(
        demos,
        np.asarray(env.consts.max_delta),
        n_rows=ppo.demo_slot,
        gamma=float(hp.gamma),
        step_penalty=env.config.step_penalty,
        env=env,
    )
    return demo_set


__all__ = [
    "DEMOSET_FIELDS",
    "CheckedDemos",
    "check_claims",
    "check_demos",
    "demo_files",
    "is_demo_set_file",
    "load_demos",
    "read_demo_set",
    "replay_config",
    "replay_env",
    "require_usable",
    "retimed",
]
