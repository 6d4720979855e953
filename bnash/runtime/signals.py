"""SIGTERM as an exception, so that a ``with`` block unwinds on it as it does on Ctrl-C.

Python's default SIGTERM ends the process at once: no ``finally`` runs, no context manager exits,
and an open tracking run would stay RUNNING until the next heal. Inside :func:`sigterm_raises` the
signal raises :class:`TerminatedError` instead, so :func:`bnash.tracking.run` can close the run
FAILED and say why.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator
from typing import Any


class TerminatedError(Exception):
    """SIGTERM arrived: unwind so the run is marked FAILED."""


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`TerminatedError`; the previous handler comes back after."""
    try:
        previous = signal.getsignal(signal.SIGTERM)

        def handler(signum: int, frame: Any) -> None:
            raise TerminatedError(f"terminated by signal {signum}")

        signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread (a Ray worker): Ray handles termination there
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
