"""The ten demonstrations that ship in the repository's ``demos/`` folder, listed by its manifest."""

from __future__ import annotations

import hashlib
import json
import os

import numpy as np

from winjax.demos.io import MAX_BYTES, load_demos
from winjax.demos.schema import DemoError, Demos, concat_episodes

BUNDLED_DIR = os.path.join(
    os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "demos"
)
MANIFEST = "manifest.json"
MAX_MANIFEST_BYTES = 1 << 20


def sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_manifest(folder: str = BUNDLED_DIR) -> dict:
    """The manifest: per file its sha256, seed, length, key states, validator score and size.

    Raises `DemoError` naming ``manifest.json`` and the field if it is missing or malformed.
    """
    path = os.path.join(folder, MANIFEST)
    if not os.path.isfile(path):
        raise DemoError(path, "file", "a demonstration manifest (run demos/make_bundled.py)", "no such file")
    size = os.path.getsize(path)
    if size > MAX_MANIFEST_BYTES:
        raise DemoError(path, "file", f"at most {MAX_MANIFEST_BYTES} bytes", f"{size} bytes")
    try:
        with open(path, encoding="utf-8") as f:
            manifest = json.load(f)
    except (ValueError, UnicodeDecodeError) as e:
        raise DemoError(path, "file", "a UTF-8 JSON object", f"{type(e).__name__}: {e}") from None
    files = manifest.get("files") if isinstance(manifest, dict) else None
    if not isinstance(files, list) or not files:
        raise DemoError(path, "files", "a non-empty list of {file, sha256} entries", f"{files!r:.60}")
    for i, entry in enumerate(files):
        name = entry.get("file") if isinstance(entry, dict) else None
        if not isinstance(name, str) or os.path.basename(name) != name or not name.endswith(".npz"):
            raise DemoError(
                path, f"files[{i}].file", "the name of an .npz file in the folder", f"{name!r:.60}"
            )
        if not isinstance(entry.get("sha256"), str):
            raise DemoError(path, f"files[{i}].sha256", "a hex digest", f"{entry.get('sha256')!r:.60}")
    return manifest


def within_ulps(a: np.ndarray, b: np.ndarray, max_ulp: int, atol: float) -> np.ndarray:
    """bool mask: ``|a - b| <= max(atol, max_ulp ulps of the larger magnitude in a's dtype)``."""
    big = np.maximum(np.abs(a), np.abs(b)).astype(a.dtype)
    diff = np.abs(a.astype(np.float64) - b.astype(np.float64))
    return diff <= np.maximum(atol, max_ulp * np.spacing(big).astype(np.float64))


def regeneration_problems(shipped: str, made: str, promise: dict) -> list[str]:
    """How a regenerated demo file ``made`` breaks the manifest's cross-machine ``promise`` against
    the ``shipped`` one (empty: it keeps it). Non-float arrays (metadata included) must be equal;
    float arrays within ``states_atol`` or ``states_max_ulp`` ulps, ``actions`` within
    ``actions_max_ulp`` ulps."""
    problems = []
    with np.load(shipped) as a, np.load(made) as b:
        if sorted(a.files) != sorted(b.files):
            return [f"members {sorted(a.files)} != {sorted(b.files)}"]
        for name in sorted(a.files):
            x, y = a[name], b[name]
            if (x.dtype, x.shape) != (y.dtype, y.shape):
                problems.append(f"{name}: {x.dtype}{list(x.shape)} != {y.dtype}{list(y.shape)}")
            elif not np.issubdtype(x.dtype, np.floating):
                if not np.array_equal(x, y):
                    problems.append(f"{name}: not equal")
            else:
                ulps = promise["actions_max_ulp" if name == "actions" else "states_max_ulp"]
                ok = within_ulps(x, y, ulps, promise["states_atol"])
                if not ok.all():
                    worst = float(np.max(np.abs(x.astype(np.float64) - y.astype(np.float64))))
                    problems.append(f"{name}: {int((~ok).sum())} values outside (max |diff| {worst:.3g})")
    return problems


def bundled_paths(folder: str = BUNDLED_DIR, verify: bool = True) -> list[str]:
    """The files of a folder's manifest, in its order; with ``verify``, each file's checksum is checked
    (after its size, so that no huge file is read)."""
    paths = []
    for entry in read_manifest(folder)["files"]:
        path = os.path.join(folder, entry["file"])
        if verify:
            if not os.path.isfile(path):
                raise DemoError(path, "file", f"the file {MANIFEST} lists", "no such file")
            size = os.path.getsize(path)
            if size > MAX_BYTES:
                raise DemoError(path, "file", f"at most {MAX_BYTES} bytes", f"{size} bytes")
            found = sha256(path)
            if found != entry["sha256"]:
                raise DemoError(path, "sha256", f"{entry['sha256']} (as {MANIFEST} lists)", found)
        paths.append(path)
    return paths


def load_bundled(scene=None, folder: str = BUNDLED_DIR, verify: bool = True) -> Demos:
    """All bundled demonstrations as one set (episode i = the manifest's file i).

    Args:
        scene: a `Scene` or `Env` whose scene the demos must have been recorded on (checked).
        folder: where the files and the manifest are.
        verify: check each file's sha256 against the manifest.
    """
    sets = [load_demos(p, scene=scene) for p in bundled_paths(folder, verify)]
    episodes = [s.episode(e) for s in sets for e in range(s.num_episodes)]
    meta = dict(sets[0].metadata)
    meta["bundled_files"] = [os.path.basename(p) for p in bundled_paths(folder, verify=False)]
    return Demos.create(concat_episodes(episodes), meta)


def bundled_env_config(**overrides):
    """The env the bundled demos were recorded on: C MuJoCo, one thread, a 20000-step limit.

    Only the scene must match for replay (the validator checks its hash); ``max_steps`` is raised
    above the training default (3000) because the demonstrations last 5800-7900 steps.
    """
    from winjax.env import EnvConfig

    return EnvConfig(**{"backend": "c", "max_steps": 20000, "nthread": 1, **overrides})
