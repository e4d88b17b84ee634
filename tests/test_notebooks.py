"""Every notebook runs top to bottom at small settings; no cell errors and no plot is blank. The
repository keeps them without outputs, and they import only names the API reference documents."""

import ast
import base64
import glob
import io
import json
import os
import re

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NOTEBOOKS = sorted(glob.glob(os.path.join(ROOT, "notebooks", "*.ipynb")))
IDS = [os.path.basename(p) for p in NOTEBOOKS]


def _code_cells(path):
    with open(path) as f:
        return [c for c in json.load(f)["cells"] if c["cell_type"] == "code"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_notebook_has_no_committed_outputs(path):
    """Outputs are made by running a notebook (the test below does), never stored: none go stale."""
    for i, cell in enumerate(_code_cells(path)):
        assert not cell["outputs"] and cell["execution_count"] is None, (
            f"{os.path.basename(path)}: code cell {i} has committed outputs; clear them before committing"
        )


def _documented() -> set[str]:
    with open(os.path.join(ROOT, "docs", "api.md")) as f:
        return set(re.findall(r"^::: (\S+)$", f.read(), re.M))


def _public(module: str, name: str | None, documented: set[str]) -> bool:
    """``module.name`` (or ``module``) is in the API reference, itself or through a documented module, or
    is one of winjax's top-level names."""
    import winjax

    if name is not None and name.startswith("_"):
        return False
    if module == "winjax" and (name is None or name in winjax.__all__):
        return True
    full = module if name is None else f"{module}.{name}"
    return (
        full in documented
        or module in documented
        or (name in winjax.__all__ and module.startswith("winjax."))
    )


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_notebook_imports_only_documented_names(path):
    documented, private = _documented(), []
    for cell in _code_cells(path):
        code = "\n".join(
            ln for ln in "".join(cell["source"]).splitlines() if not ln.lstrip().startswith(("%", "!"))
        )
        for node in ast.walk(ast.parse(code)):
            if isinstance(node, ast.Import):
                private += [
                    a.name
                    for a in node.names
                    if a.name.startswith("winjax") and not _public(a.name, None, documented)
                ]
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("winjax"):
                private += [
                    f"{node.module}.{a.name}"
                    for a in node.names
                    if not _public(node.module, a.name, documented)
                ]
    assert not private, (
        f"{os.path.basename(path)} imports names the API reference does not document: {private}"
    )


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_notebook_executes_and_draws(path, monkeypatch):
    import matplotlib.image
    import nbformat
    from nbclient import NotebookClient

    monkeypatch.setenv("WINJAX_SMALL", "1")
    nb = nbformat.read(path, as_version=4)
    NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": os.path.dirname(path)}}
    ).execute()
    images = [
        o["data"]["image/png"]
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.get("outputs", [])
        if "data" in o and "image/png" in o["data"]
    ]
    assert images, f"{os.path.basename(path)} draws nothing"
    for png in images:
        img = matplotlib.image.imread(io.BytesIO(base64.b64decode(png)), format="png")
        assert np.asarray(img)[..., :3].std() > 0.02, "a blank plot"
