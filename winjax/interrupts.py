"""Ctrl-C: the flag a training loop polls, and named points at which a test can send the signal.

The first SIGINT of a run asks its loop to stop at the next safe point (saving what was trained); a
second one raises ``KeyboardInterrupt`` at once, which `winjax.cli.main` turns into exit code 130 with a
one-line message. Imports no JAX.
"""

from __future__ import annotations

import os
import signal
import sys
import threading

SIGINT_AT_ENV = "WINJAX_SIGINT_AT"
POINTS = ("startup", "setup", "compile", "train", "eval", "checkpoint")

_reached: dict[str, int] = {}
# A Ctrl-C that came while Python ran a garbage-collector callback (JAX has one), where a raised
# KeyboardInterrupt would be printed as "Exception ignored" and lost: the next `point` raises it.
_pending = False


def _in_gc_callback(frame) -> bool:
    import gc

    codes = {getattr(cb, "__code__", None) for cb in gc.callbacks}
    while frame is not None:
        if frame.f_code in codes:
            return True
        frame = frame.f_back
    return False


def _abort(signum, frame):
    """SIGINT outside a training loop: ``KeyboardInterrupt`` now, or at the next `point` where it
    came inside a garbage-collector callback."""
    global _pending
    if _in_gc_callback(frame):
        _pending = True
        return
    raise KeyboardInterrupt


def catch_start_up() -> None:
    """Installs `_abort` for SIGINT (main thread only), so that no Ctrl-C before the training loop's
    `InterruptFlag` is lost."""
    global _pending
    _pending = False
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _abort)


def _raise_pending() -> None:
    global _pending
    if _pending:
        _pending = False
        raise KeyboardInterrupt


class InterruptFlag:
    """While entered (main thread only), the first Ctrl-C sets ``requested``; a second one aborts."""

    def __init__(self):
        self.requested = False
        self._previous = None

    def _handler(self, signum, frame):
        if self.requested:
            _abort(signum, frame)
            return
        self.requested = True
        print(
            "\nwinjax: interrupted: stopping at the next safe point, saving what was trained "
            "(Ctrl-C again aborts)",
            file=sys.stderr,
            flush=True,
        )

    def __enter__(self):
        _raise_pending()
        _reached.clear()
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc):
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None


def point(name: str) -> None:
    """Marks that a run reaches point ``name`` (one of `POINTS`).

    Where the environment variable ``WINJAX_SIGINT_AT`` is ``name``, or ``name:k`` for the k-th time
    (counted from the start of the training loop), the process sends itself SIGINT here, as a Ctrl-C
    at that moment would: tests interrupt a run at a chosen point this way without racing its clock.
    """
    _raise_pending()
    spec = os.environ.get(SIGINT_AT_ENV)
    if not spec:
        return
    wanted, _, nth = spec.partition(":")
    if wanted != name:
        return
    _reached[name] = _reached.get(name, 0) + 1
    if _reached[name] == int(nth or 1):
        os.kill(os.getpid(), signal.SIGINT)
