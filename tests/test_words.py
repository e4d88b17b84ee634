"""The product speaks of the product: no file of the repository talks about how it was developed.

README, docs, code, comments, tests, notebooks, result files and the changelog describe winjax, its
task and its results. Words about the development process (its working periods, the remote machines it
borrowed and their time budgets, tracker numbers, dated references) date the text the day they are
written, and "seed" means a PRNG seed only: the paper is "the paper" or Huang & Zou (2024).

The patterns and their examples are spelt with character classes and joined fragments, so that a plain
grep of the repository for those words finds real uses only, never this file.
"""

import os
import re
import subprocess

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BINARY = (".png", ".gif", ".jpg", ".npz", ".hdf5", ".whl", ".tar.xz")

# Each pattern with what to write instead.
PATTERNS = {
    r"\bs[e]ssions?\b": "say what ran: a run, a process, a pytest run",
    r"\bt[a]ken back\b|\bl[e]nt\b": "name the device, not how it was had",
    r"\bd[e]vice time\b|\b(device|gpu|h100|h200) calls?\b|\bcall's (time )?limit\b|\bone call's\b": "name the device and the run",
    r"\bi[s]sues? #?[0-9]+\b": "say what the change does; history goes to CHANGELOG.md",
    r"\bs[e]ed paper\b|\bs[e]ed'?s (own )?stack\b|\bthe s[e]ed's (paper|method|protocol|task|experiment)\b": "'the paper' or Huang & Zou (2024)",
    r"\btoday'?s\b|\byesterday\b": "name the setting or the version",
}
# pytest's own vocabulary, not the development process.
ALLOWED = ('scope="package"',)


def _files() -> list[str]:
    try:
        out = subprocess.run(
            ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.split("\n")
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: no list of the repository's files")
    here = os.path.relpath(__file__, ROOT)
    return sorted(
        f for f in out if f and f != here and not f.endswith(BINARY) and os.path.isfile(os.path.join(ROOT, f))
    )


def test_no_file_speaks_of_the_development_process():
    found = []
    for name in _files():
        try:
            with open(os.path.join(ROOT, name), encoding="utf-8") as f:
                lines = f.read().splitlines()
        except UnicodeDecodeError:
            continue
        for n, line in enumerate(lines, 1):
            for pattern, instead in PATTERNS.items():
                m = re.search(pattern, line, re.IGNORECASE)
                if m:
                    found.append(f"{name}:{n}: {m.group(0)!r} ({instead})")
    assert not found, "words about the development process:\n" + "\n".join(found)


def test_the_patterns_catch_what_they_are_for():
    caught = [
        "as in " + "sess" + "ion 7",
        "the machine was " + "tak" + "en back",
        "a " + "le" + "nt GPU",
        "with the " + "device ti" + "me left",
        "two GPU " + "calls",
        "is" + "sue 7: the strategies",
        "the " + "se" + "ed paper's method",
        "the " + "se" + "ed's stack",
        "today's shaping",
    ]
    for text in caught:
        assert any(re.search(p, text, re.IGNORECASE) for p in PATTERNS), text
    for text in (
        "seed 0 alone",
        "each seed's HParams",
        "a host callback",
        "jax #33761",
        "silent",
        "excellent",
    ):
        assert not any(re.search(p, text, re.IGNORECASE) for p in PATTERNS), text
