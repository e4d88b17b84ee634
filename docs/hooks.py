"""MkDocs hook: files that live outside ``docs/`` become part of the site.

The published results (``benchmarks/results/``), the notebooks and ``CHANGELOG.md`` are added as if
they were in ``docs/`` (``results/<file>``, ``notebooks/<file>``, ``changelog.md``), so the pages link
to them and a strict build checks each of those links.
"""

from __future__ import annotations

import os

from mkdocs.structure.files import File

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FOLDERS = {"results": os.path.join("benchmarks", "results"), "notebooks": "notebooks"}


def on_files(files, config):
    for uri, folder in FOLDERS.items():
        where = os.path.join(ROOT, folder)
        for name in sorted(os.listdir(where)):
            if os.path.isfile(os.path.join(where, name)) and not name.startswith("."):
                files.append(File.generated(config, f"{uri}/{name}", abs_src_path=os.path.join(where, name)))
    files.append(File.generated(config, "changelog.md", abs_src_path=os.path.join(ROOT, "CHANGELOG.md")))
    return files
