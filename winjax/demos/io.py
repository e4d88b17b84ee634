"""The native file: one compressed ``.npz`` per demonstration set, written atomically.

The archive holds the stored fields of `winjax.demos.schema.FIELDS` under their names and the JSON
metadata as UTF-8 bytes under ``__metadata__``. Reading checks the size first (no zip bomb is
expanded), then every member, then the arrays and the metadata; any problem raises `DemoError`
naming the file, the field, what was expected and what was found.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import tempfile
import zipfile

import numpy as np

from winjax.demos.schema import STORED, DemoError, Demos, check_arrays, check_metadata

METADATA_KEY = "__metadata__"
MAX_BYTES = 1 << 30  # refuse files (and their expanded members) larger than this


@contextlib.contextmanager
def atomic_path(path: str, suffix: str = ""):
    """Yields a temporary path beside ``path``; on success renames it onto ``path``, else removes it."""
    path = os.path.abspath(path)
    folder = os.path.dirname(path)
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=".tmp" + suffix, dir=folder)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; the result is an ordinary file
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.remove(tmp)
        raise


def save_demos(path: str, demos: Demos) -> str:
    """Writes ``demos`` to ``path`` (.npz) atomically: the old file stays whole until the new one is.

    Checks the set first; nothing is written if it is invalid. Returns the absolute path.
    """
    path = str(path)
    if not path.endswith(".npz"):
        raise ValueError(f"{path}: a demonstration file must end with .npz")
    check_arrays(demos.arrays, path)
    check_metadata(demos.metadata, path)
    meta = np.frombuffer(json.dumps(demos.metadata, sort_keys=True).encode(), np.uint8)
    arrays = {name: demos.arrays[name] for name in STORED}
    with atomic_path(path) as tmp:
        _write_npz(tmp, {**arrays, METADATA_KEY: meta})
    return os.path.abspath(path)


def _write_npz(path: str, arrays: dict) -> None:
    """An ``.npz`` that ``np.load`` reads, with LZMA members (about 20% smaller than deflate on these
    float32 logs) and fixed member dates, so the same arrays give the same bytes."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_LZMA, allowZip64=True) as z:
        for name in sorted(arrays):
            info = zipfile.ZipInfo(name + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_LZMA
            with z.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.ascontiguousarray(arrays[name]), allow_pickle=False)


def npz_members(path: str, max_bytes: int = MAX_BYTES) -> set[str]:
    """The array names of the ``.npz`` archive ``path``, after checking its size, before expanding it.

    Raises `DemoError` (field ``file``) for a missing file, a file or expanded content larger than
    ``max_bytes`` (checked before anything is read), and anything that is not a zip archive.
    """
    if not os.path.isfile(path):
        raise DemoError(path, "file", "an existing .npz file", "no such file")
    size = os.path.getsize(path)
    if size > max_bytes:
        raise DemoError(path, "file", f"at most {max_bytes} bytes", f"{size} bytes")
    try:
        with zipfile.ZipFile(path) as z:
            infos = z.infolist()
    except (zipfile.BadZipFile, OSError, ValueError) as e:
        raise DemoError(path, "file", "a zip archive (.npz)", f"{type(e).__name__}: {e}") from None
    expanded = sum(i.file_size for i in infos)
    if expanded > max_bytes:
        raise DemoError(
            path, "file", f"at most {max_bytes} bytes of arrays", f"{expanded} bytes when expanded"
        )
    return {i.filename[:-4] if i.filename.endswith(".npy") else i.filename for i in infos}


def read_npz(path: str, allowed, max_bytes: int = MAX_BYTES) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` archive ``path``, each of them one of the names ``allowed``.

    Pickled (object) arrays are refused; any problem raises `DemoError` naming the file and member.
    """
    members = npz_members(path, max_bytes)
    unknown = sorted(members - set(allowed))
    if unknown:
        raise DemoError(path, unknown[0], f"only the fields {', '.join(allowed)}", "an unknown member")
    arrays = {}
    try:
        npz = np.load(path, allow_pickle=False)
    except Exception as e:  # noqa: BLE001 (numpy raises many kinds for broken archives)
        raise DemoError(path, "file", "a readable .npz archive", f"{type(e).__name__}: {e}") from None
    with npz:
        for name in sorted(members):
            try:
                arrays[name] = npz[name]
            except Exception as e:  # noqa: BLE001
                raise DemoError(path, name, "a readable array", f"{type(e).__name__}: {e}") from None
    return arrays


def parse_metadata(raw: bytes, source: str, field: str = "metadata") -> dict:
    """The JSON metadata ``raw`` (bytes or str), parsed; `DemoError` if it is not UTF-8 JSON (that it is
    an object with the required keys, `winjax.demos.schema.check_metadata` checks)."""
    try:
        return json.loads(raw.decode() if isinstance(raw, bytes) else raw)
    except (ValueError, UnicodeDecodeError, TypeError, AttributeError) as e:
        raise DemoError(source, field, "a UTF-8 JSON object", f"{type(e).__name__}: {e}") from None


def load_demos(path: str, scene=None, max_bytes: int = MAX_BYTES) -> Demos:
    """Reads and checks a demonstration set.

    Args:
        path: the ``.npz`` file.
        scene: a `winjax.scene.Scene` or `winjax.env.Env`; if given, the file's metadata must
            describe this scene (`check_scene`: demos of another scene version replay differently).
        max_bytes: the largest file, and the largest expanded content, accepted.
    """
    path = str(path)
    arrays = read_npz(path, (*STORED, METADATA_KEY), max_bytes)
    meta_bytes = arrays.pop(METADATA_KEY, None)
    if meta_bytes is None:
        raise DemoError(path, "metadata", "a JSON object under __metadata__", "none (missing)")
    if meta_bytes.dtype != np.uint8 or meta_bytes.ndim != 1:
        raise DemoError(
            path,
            "metadata",
            "UTF-8 JSON bytes (uint8[n]) under __metadata__",
            f"{meta_bytes.dtype}{list(meta_bytes.shape)}",
        )
    meta = parse_metadata(meta_bytes.tobytes(), path)
    demos = Demos.create(arrays, meta, source=path)
    if scene is not None:
        check_scene(demos, scene, path)
    return demos


def check_scene(demos: Demos, scene, source: str = "<memory>") -> None:
    """Raises `DemoError` unless the set's metadata describes ``scene`` (a Scene or Env).

    The hash alone is not enough: a file may carry the current scene's hash and claim another
    control rate. So every field of ``metadata.scene`` must equal the scene's, and
    ``metadata.control_dt`` its control period.
    """
    scene = getattr(scene, "scene", scene)
    meta = demos.metadata
    found = meta.get("scene_hash")
    if found != scene.config_hash:
        raise DemoError(
            source,
            "metadata.scene_hash",
            f"{scene.config_hash} (the current scene; re-record or regenerate the demonstrations "
            "with demos/make_bundled.py after a scene change)",
            f"{found}",
        )
    claimed = meta.get("scene")
    if not isinstance(claimed, dict):
        raise DemoError(
            source, "metadata.scene", "the SceneConfig fields as a JSON object", f"{claimed!r:.60}"
        )
    # Both through JSON, so that tuples (a set in memory) compare with lists (a file) and floats keep
    # every bit.
    actual = json.loads(json.dumps(dataclasses.asdict(scene.config)))
    claimed = json.loads(json.dumps(claimed, default=repr))
    for name, want in actual.items():
        if name not in claimed:
            raise DemoError(source, f"metadata.scene.{name}", f"{want!r} (the scene's)", "none (missing)")
        if claimed[name] != want:
            raise DemoError(
                source, f"metadata.scene.{name}", f"{want!r} (the scene's)", f"{claimed[name]!r:.60}"
            )
    dt = meta.get("control_dt")
    if not math.isclose(dt, scene.config.control_dt, rel_tol=1e-9):
        raise DemoError(
            source,
            "metadata.control_dt",
            f"{scene.config.control_dt!r} (the scene's control period)",
            f"{dt!r}",
        )
