"""Ending a run cleanly on SIGINT / SIGTERM (docs/reliability.md, "Signals").

A signal does not raise inside the solver: it sets a :class:`StopRequest`, which the time
loop polls once per step, so the run ends between steps, writes its final checkpoint and
``run.json`` with status "interrupted" and the time and step reached, and the command
exits with 128 + the signal's number (130 for Ctrl-C, 143 for SIGTERM). A second Ctrl-C
raises KeyboardInterrupt at once (for a run that is stuck in a long solve).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

#: The signals that end a run cleanly.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequest:
    """Whether the run was asked to stop, and why; call it to poll (None: go on)."""

    def __init__(self) -> None:
        self.reason: str | None = None
        self.signum: int | None = None
        self._extra: list[Callable[[], str | None]] = []

    def set(self, reason: str, signum: int | None = None) -> None:
        if self.reason is None:
            self.reason, self.signum = reason, signum

    def also(self, poll: Callable[[], str | None]) -> None:
        """Also stop when ``poll()`` returns a reason (a comparison's stop event)."""
        self._extra.append(poll)

    def __call__(self) -> str | None:
        if self.reason is None:
            for poll in self._extra:
                reason = poll()
                if reason:
                    self.set(reason)
                    break
        return self.reason

    @property
    def exit_code(self) -> int:
        """128 + the signal's number; 130 (as for Ctrl-C) when no signal was received."""
        return 128 + (self.signum if self.signum is not None else int(signal.SIGINT))


@contextmanager
def catch_signals(stop: StopRequest) -> Iterator[StopRequest]:
    """Route SIGINT and SIGTERM to ``stop`` while the block runs (main thread only: in a
    worker thread, e.g. on a Dask worker, signals stay with the process's own handlers)."""
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum, frame) -> None:
        if stop.signum == signal.SIGINT and signum == signal.SIGINT:
            raise KeyboardInterrupt  # the second Ctrl-C
        stop.set(f"interrupted by {signal.Signals(signum).name}", signum)

    previous = {sig: signal.signal(sig, handler) for sig in STOP_SIGNALS}
    try:
        yield stop
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
