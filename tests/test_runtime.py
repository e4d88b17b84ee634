"""The XLA:CPU flag that keeps MJX usable is set for the tests, and its absence is reported."""

import os
import subprocess
import sys


def test_tests_run_with_the_legacy_cpu_fusion_route():
    assert "--xla_cpu_use_fusion_emitters=false" in os.environ.get("XLA_FLAGS", "")


def test_mjx_on_cpu_without_the_flag_warns():
    code = (
        "import warnings, jax\n"
        "from winjax.physics.mjx_backend import MjxPhysics\n"
        "from winjax.scene import build_scene\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    MjxPhysics.create(build_scene().mj_model, 4)\n"
        "print('WARNED' if any('fusion_emitters' in str(x.message) for x in w) else 'SILENT')\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert "WARNED" in out.stdout, out.stdout + out.stderr
