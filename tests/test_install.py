"""A non-editable install works: the wheel, installed into a fresh venv, runs ``winjax --help``, a tiny
``winjax train`` and ``winjax bench env`` from a folder outside the repository."""

import json
import os
import pathlib
import shutil
import site
import subprocess
import sys

import pytest
from test_cli import TINY

ROOT = pathlib.Path(__file__).resolve().parent.parent


def _run(cmd, cwd, env, timeout=240):
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{cmd[:3]} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """A venv holding winjax from its wheel, the dependencies taken from this interpreter's packages."""
    tmp = tmp_path_factory.mktemp("install")
    # The wheel of a copy of the sources, so that no build files land in the repository.
    src = tmp / "src"
    shutil.copytree(ROOT / "winjax", src / "winjax", ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    dist = tmp / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(dist), str(src)], tmp, env)
    (wheel,) = dist.glob("winjax-*.whl")
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp, env)
    python = venv / "bin" / "python"
    purelib = _run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], tmp, env)
    # This interpreter's packages, as plain path entries: `--system-site-packages` would give the base
    # Python's instead of a venv's, and a path entry runs no .pth file there (so no editable winjax).
    parents = [p for p in (*site.getsitepackages(), site.getusersitepackages()) if os.path.isdir(p)]
    pathlib.Path(purelib.strip(), "parent_packages.pth").write_text("\n".join(parents) + "\n")
    _run([str(python), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)], tmp, env)
    work = tmp / "elsewhere"
    work.mkdir()
    return venv, work, env


def test_the_wheel_installs_and_its_commands_run_outside_the_repository(installed):
    venv, work, env = installed
    where = _run([str(venv / "bin" / "python"), "-c", "import winjax; print(winjax.__file__)"], work, env)
    assert pathlib.Path(where.strip()).is_relative_to(venv), where
    winjax = str(venv / "bin" / "winjax")
    assert "train" in _run([winjax, "--help"], work, env)
    assert "env" in _run([winjax, "bench", "--help"], work, env)
    _run(
        [winjax, "train", "--out", "run", "--no-progress", "--set", *TINY, "run.budget_updates=2"], work, env
    )
    with open(work / "run" / "metrics.json") as f:
        assert [e["update"] for e in json.load(f)["history"]["evals"]] == [1, 2]
    _run([winjax, "bench", "env", "--batch", "1", "--steps", "2", "--out", "env.json"], work, env)
    with open(work / "env.json") as f:
        result = json.load(f)
    assert result["benchmark"] == "env_throughput" and result["rows"][0]["winjax"]["control_steps_per_s"] > 0
