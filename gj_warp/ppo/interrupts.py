"""Ctrl-C held back while the trainer writes an iteration's record, so a row in metrics.jsonl and the state to
resume from always belong to the same iteration.

Without it a SIGINT between appending iteration k's metrics row and keeping iteration k's checkpoint copy
left a checkpoint of k − 1 beside a log of k rows: the resumed run then logged iteration k twice.

Once a Ctrl-C is being handled (the trainer writes the last completed iteration's checkpoint), further ones are
ignored until train() has finished stopping (``ignore_further`` / ``restore``): a second Ctrl-C there used to end
in a KeyboardInterrupt traceback and exit -2 (the checkpoint stayed valid: its write is atomic).
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager


class DeferredInterrupt:
    """``with deferred.section():`` delays a SIGINT that arrives inside to the end of the section."""

    def __init__(self):
        self._inside = False
        self._pending = False
        self._before_ignoring = None

    def ignore_further(self) -> None:
        """Ignore SIGINT from now until restore(): the Ctrl-C in hand is being acted on (main thread only)."""
        if threading.current_thread() is threading.main_thread() and self._before_ignoring is None:
            self._before_ignoring = signal.signal(signal.SIGINT, signal.SIG_IGN)

    def restore(self) -> None:
        """Put back the SIGINT handler ignore_further() replaced (if it did)."""
        if self._before_ignoring is not None:
            signal.signal(signal.SIGINT, self._before_ignoring)
            self._before_ignoring = None

    def _handler(self, signum, frame):
        if self._inside:
            self._pending = True
        else:
            raise KeyboardInterrupt

    @contextmanager
    def section(self):
        # signal handlers can only be set from the main thread; elsewhere Ctrl-C is not ours to handle
        if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
            yield
            return
        previous = signal.signal(signal.SIGINT, self._handler)
        self._inside, self._pending = True, False
        try:
            yield
        finally:
            self._inside = False
            signal.signal(signal.SIGINT, previous)
        if self._pending:
            raise KeyboardInterrupt
