"""The one result schema of every benchmark, and its writer.

A result file is one JSON object. Its first keys say where it came from; the rest is the benchmark's own
payload (``config``, ``rows``, ``analysis``...)::

    {"schema": "winjax-result/1", "benchmark": "env_throughput",
     "commit": "3865eb0...", "command": "python benchmarks/env_throughput.py --backend c",
     "date": "2026-12-14T03:46:35+00:00", "device": "NVIDIA H100 80GB HBM3 x1",
     "versions": {"python": "3.12.3", "jax": "0.11.2", ...}, ...}

Benchmarks write into ``runs/`` by default (ignored by git). Publishing a result is a deliberate copy
into ``benchmarks/results/<id>.json`` plus an entry in ``benchmarks/results/index.json``.
"""

from __future__ import annotations

import datetime
import importlib.metadata as md
import json
import math
import os
import platform
import re
import shlex
import shutil
import subprocess
import sys

SCHEMA = "winjax-result/1"
# The keys every result file starts with, in this order.
PROVENANCE_KEYS = ("schema", "benchmark", "commit", "command", "date", "device", "versions")
# Where benchmarks write unless told otherwise (ignored by git).
RUNS_DIR = "runs"
# Where published results live, each listed in the index there.
RESULTS_DIR = os.path.join("benchmarks", "results")
INDEX_FILE = "index.json"
INDEX_SCHEMA = "winjax-results-index/1"
# What every index entry says (``plots``, the figures drawn from the result, is optional).
INDEX_KEYS = ("id", "file", "benchmark", "command", "device", "commit", "date")
_ID = re.compile(r"^[a-z0-9]+(_[a-z0-9]+)*$")
# The packages whose versions decide winjax's speed and results.
STACK = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "brax", "flax", "optax", "warp-lang", "mujoco-warp")


def versions(packages: tuple[str, ...] = STACK) -> dict:
    """``{"python": ..., package: version}`` for the installed ones of ``packages`` (others left out)."""
    out = {"python": platform.python_version()}
    for name in packages:
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            pass
    return out


def device_name() -> str:
    """The first JAX device in words, e.g. ``"NVIDIA H100 80GB HBM3 x1"`` or ``"CPU (2 cores, x86_64)"``."""
    import jax

    d = jax.devices()[0]
    if d.platform == "cpu":
        return f"CPU ({os.cpu_count()} cores, {platform.processor() or platform.machine()})"
    return f"{d.device_kind} x{jax.device_count()}"


def device_detail() -> dict:
    """The first JAX device and the host in fields, a result's ``device_detail``."""
    import jax

    d = jax.devices()[0]
    return {
        "platform": d.platform,
        "device_kind": getattr(d, "device_kind", "cpu"),
        "device_count": jax.device_count(),
        "cpu_count": os.cpu_count(),
        "host": platform.node(),
    }


def commit() -> str | None:
    """The git commit of the winjax checkout (``+dirty`` when tracked files differ from it); None
    outside a git checkout."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", root, *args], capture_output=True, text=True, check=True, timeout=30
        ).stdout.strip()

    try:
        sha = git("rev-parse", "HEAD")
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        return None
    return sha + ("+dirty" if dirty else "")


def command(argv: list[str] | None = None) -> str:
    """The command line that started this process, as one would type it again.

    A console script (``winjax bench ...``) is named by its name, a script by ``python PATH`` and a
    module by ``python -m NAME``; the interpreter's own path is left out.
    """
    argv = list(sys.orig_argv if argv is None else argv)
    if argv and os.path.basename(argv[0]).startswith("python"):
        argv = argv[1:]
    if not argv:
        return "python"
    if argv[0].startswith("-"):  # python -m NAME, python -c CODE, python -X... SCRIPT
        return shlex.join(["python", *argv])
    first = argv[0]
    if first.endswith(".py"):
        return shlex.join(["python", os.path.relpath(first) if os.path.isabs(first) else first, *argv[1:]])
    return shlex.join([os.path.basename(first), *argv[1:]])


def stamp(benchmark: str, device: str | None = None) -> dict:
    """The provenance keys of a result (`PROVENANCE_KEYS`), for this process and this moment."""
    return {
        "schema": SCHEMA,
        "benchmark": benchmark,
        "commit": commit(),
        "command": command(),
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "device": device_name() if device is None else device,
        "versions": versions(),
    }


def stamped(benchmark: str, **payload) -> dict:
    """A result of the one schema: provenance (`stamp`), the device in detail, then ``payload``."""
    return {**stamp(benchmark), "device_detail": device_detail(), **payload}


def check(result: dict, where: str = "result") -> None:
    """Raises ValueError naming the first missing or malformed provenance key of ``result``."""
    if not isinstance(result, dict):
        raise ValueError(f"{where}: expected a JSON object, found {type(result).__name__}")
    for key in PROVENANCE_KEYS:
        if key not in result:
            raise ValueError(f"{where}: no {key!r} key (a {SCHEMA} result starts with {PROVENANCE_KEYS})")
    if result["schema"] != SCHEMA:
        raise ValueError(f"{where}: schema {result['schema']!r}, expected {SCHEMA!r}")
    try:
        date = datetime.datetime.fromisoformat(result["date"])
    except (TypeError, ValueError):
        raise ValueError(f"{where}: date {result['date']!r} is not ISO 8601") from None
    if date.utcoffset() != datetime.timedelta(0):
        raise ValueError(f"{where}: date {result['date']!r} is not in UTC")
    for key in ("benchmark", "command", "device"):
        if not isinstance(result[key], str) or not result[key]:
            raise ValueError(f"{where}: {key} must be a non-empty string, found {result[key]!r}")
    if not isinstance(result["versions"], dict) or "python" not in result["versions"]:
        raise ValueError(f"{where}: versions must map package names to versions, python included")


def plain(x):
    """NumPy values as Python ones, dataclasses as dicts, NaN and inf as None (valid JSON everywhere)."""
    import dataclasses

    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [plain(v) for v in x]
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return plain(dataclasses.asdict(x))
    if hasattr(x, "tolist"):  # NumPy arrays and scalars
        return plain(x.tolist())
    if x is None or isinstance(x, bool | int | str):
        return x
    return str(x)


def _number(v: float) -> str:
    """A float's JSON text. Learning curves are float32 measurements stored as float64; such a value is
    written with the fewest digits that give back the same float32 (``0.8833569``, not
    ``0.8833569288253784``), which keeps long curves at a third of their size. Other floats keep every
    digit."""
    import numpy as np

    v = float(v)  # np.float64 is a float whose repr is not JSON
    text = repr(v)
    if len(text) > 10:  # _dumps refused non-finite values already
        f32 = np.float32(v)
        if float(f32) == v:
            return str(f32)
    return text


def _dumps(x, depth: int) -> str:
    if isinstance(x, float):
        if not math.isfinite(x):
            raise ValueError(f"not valid JSON: {x}")
        return _number(x)
    if isinstance(x, dict):
        if not x:
            return "{}"
        pad = "\n" + " " * (depth + 1)
        items = (f"{json.dumps(str(k))}: {_dumps(v, depth + 1)}" for k, v in x.items())
        return "{" + pad + ("," + pad).join(items) + "\n" + " " * depth + "}"
    if isinstance(x, list | tuple):
        if all(not isinstance(v, dict | list | tuple) for v in x):
            return "[" + ", ".join(_dumps(v, depth + 1) for v in x) + "]"
        pad = "\n" + " " * (depth + 1)
        return "[" + pad + ("," + pad).join(_dumps(v, depth + 1) for v in x) + "\n" + " " * depth + "]"
    return json.dumps(x, allow_nan=False)


def dumps(x) -> str:
    """``x`` (plain JSON values) as a result file's text: objects one key a line, a list of numbers or
    strings on one line, float32 values in their shortest form (see ``_number``)."""
    return _dumps(x, 0)


def write_result(path: str, result: dict) -> str:
    """Writes ``result`` (its provenance keys first) to ``path`` whole or not at all; returns ``path``.

    The file is written to a temporary name and renamed into place, so a run stopped mid-write leaves
    the previous file (or none), never half of one.
    """
    check(result, path)
    ordered = {k: result[k] for k in PROVENANCE_KEYS}
    ordered.update((k, v) for k, v in result.items() if k not in ordered)
    text = dumps(plain(ordered))
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        with open(tmp, "w") as f:
            f.write(text + "\n")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def default_out(name: str) -> str:
    """``runs/<name>``: where a benchmark writes unless ``--out`` says otherwise."""
    return os.path.join(RUNS_DIR, name)


def read_index(folder: str = RESULTS_DIR) -> list[dict]:
    """The entries of ``folder``'s index (none if it has no index yet), each checked."""
    path = os.path.join(folder, INDEX_FILE)
    if not os.path.exists(path):
        return []
    with open(path) as f:
        index = json.load(f)
    if index.get("schema") != INDEX_SCHEMA:
        raise ValueError(f"{path}: schema {index.get('schema')!r}, expected {INDEX_SCHEMA!r}")
    for i, entry in enumerate(index["results"]):
        missing = [k for k in INDEX_KEYS if k not in entry]
        if missing:
            raise ValueError(f"{path}: entry {i} ({entry.get('id')!r}) lacks {', '.join(missing)}")
    return index["results"]


def write_index(folder: str, entries: list[dict]) -> str:
    """Writes ``folder``'s index, sorted by id, whole or not at all; returns its path."""
    ids = [e["id"] for e in entries]
    if len(set(ids)) != len(ids):
        raise ValueError(f"{folder}: an id is listed twice in {sorted(ids)}")
    path = os.path.join(folder, INDEX_FILE)
    text = json.dumps({"schema": INDEX_SCHEMA, "results": sorted(entries, key=lambda e: e["id"])}, indent=1)
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "w") as f:
        f.write(text + "\n")
    os.replace(tmp, path)
    return path


def publish(source: str, result_id: str, folder: str = RESULTS_DIR, replace: bool = False) -> dict:
    """Copies a result into ``folder`` as ``<result_id>.json`` and lists it in the index there.

    The plots written beside ``source`` (``<source stem>_<name>.png``, as the convergence benchmark
    names them) come along as ``<result_id>_<name>.png``. Refuses an id already published unless
    ``replace``; returns the index entry.
    """
    if not _ID.match(result_id):
        raise ValueError(f"result id {result_id!r}: expected lower-case words joined by '_'")
    try:
        with open(source) as f:
            result = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{source}: not a readable result ({e})") from e
    check(result, source)
    index = read_index(folder)
    old = [e for e in index if e["id"] == result_id]
    if old and not replace:
        raise ValueError(f"{result_id}: already published in {folder} (--replace supersedes it)")
    for name in old[0].get("plots", []) if old else []:  # the superseded figures go with it
        os.remove(os.path.join(folder, name))
    entries = [e for e in index if e["id"] != result_id]
    where, stem = os.path.split(os.path.splitext(os.path.abspath(source))[0])
    plots = sorted(f for f in os.listdir(where) if f.startswith(stem + "_") and f.endswith(".png"))
    os.makedirs(folder, exist_ok=True)
    write_result(os.path.join(folder, f"{result_id}.json"), result)
    entry = {"id": result_id, "file": f"{result_id}.json"}
    entry.update((k, result[k]) for k in INDEX_KEYS if k not in entry)
    if plots:
        entry["plots"] = [f"{result_id}_{name[len(stem) + 1 :]}" for name in plots]
        for name, target in zip(plots, entry["plots"], strict=True):
            shutil.copyfile(os.path.join(where, name), os.path.join(folder, target))
    write_index(folder, [*entries, entry])
    return entry
