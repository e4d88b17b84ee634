"""Every notebook runs top to bottom at small settings; no cell errors and no plot is blank."""

import base64
import glob
import io
import os

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NOTEBOOKS = sorted(glob.glob(os.path.join(ROOT, "notebooks", "*.ipynb")))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[os.path.basename(p) for p in NOTEBOOKS])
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
