"""Demonstrations: the file format, the teleop recorder, the scripted expert, the validator, the
paper's preprocessing into learner 6-tuples, and the bundled set.

Modules: ``schema`` (arrays, checks, `DemoError`), ``io`` (.npz), ``convert`` (robomimic, Minari,
CSV), ``teleop`` (marker -> action), ``recorder`` (headless), ``viewer`` (a person), ``expert``
(scripted), ``replay`` and ``validate``, ``preprocess`` (-> `winjax.ppo.demo.DemoSet`), ``bundled``,
and ``loading``, the one way from a file or folder to the learner's `DemoSet` (`load_demos`, also
``winjax.load_demos``). `read_demos` reads one file into a checked `Demos`.
"""

from winjax.demos.bundled import load_bundled
from winjax.demos.io import load_demos as read_demos
from winjax.demos.io import save_demos
from winjax.demos.loading import check_demos, load_demos
from winjax.demos.preprocess import to_demo_set
from winjax.demos.schema import DemoError, Demos
from winjax.demos.validate import format_report, validate

__all__ = [
    "DemoError",
    "Demos",
    "check_demos",
    "format_report",
    "load_bundled",
    "load_demos",
    "read_demos",
    "save_demos",
    "to_demo_set",
    "validate",
]
