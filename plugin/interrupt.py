"""Ctrl-C as a flag: a long run stops at its next chunk and keeps what ran, instead of
losing it to a ``KeyboardInterrupt`` raised anywhere."""

from __future__ import annotations

import contextlib
import signal
import threading


class _Sigint:
    """Whether Ctrl-C came: call it."""

    def __init__(self):
        self.caught = False

    def __call__(self) -> bool:
        return self.caught


_held: _Sigint | None = None  # the flag of the outermost held_sigint block


@contextlib.contextmanager
def held_sigint():
    """For the block, Ctrl-C sets a flag instead of raising (main thread only); yields
    the flag, a callable that is true once Ctrl-C came. Nested blocks share the
    outermost one's flag, so that no Ctrl-C falls between them."""
    global _held
    if _held is not None:
        yield _held
        return
    flag = _Sigint()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def on_sigint(signum, frame):
        flag.caught = True

    old = signal.signal(signal.SIGINT, on_sigint)
    _held = flag
    try:
        yield flag
    finally:
        _held = None
        signal.signal(signal.SIGINT, old if old is not None else signal.SIG_DFL)


def holding() -> bool:
    """Whether a ``held_sigint`` block is open."""
    return _held is not None
