"""The documentation site builds in strict mode: a broken link, anchor or API reference fails it."""

import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_site_builds_strict_with_the_api_reference_and_the_results(tmp_path):
    site = tmp_path / "site"
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", "mkdocs.yml", "-d", str(site)],
        cwd=ROOT,
        env=dict(os.environ, NO_MKDOCS_2_WARNING="1"),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    api = (site / "api" / "index.html").read_text()
    for name in ("winjax.ppo.driver.train", "winjax.env.config.EnvConfig", "winjax.bench.provenance"):
        assert f'id="{name}"' in api, f"the API reference lacks {name}"
    assert (site / "results" / "index.json").is_file() and (site / "changelog" / "index.html").is_file()
