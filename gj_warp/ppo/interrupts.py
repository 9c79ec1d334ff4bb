"""Ctrl-C held back while the trainer writes an iteration's record, so a row in metrics.jsonl and the state to
resume from always belong to the same iteration.

Without it a SIGINT between appending iteration k's metrics row and keeping iteration k's checkpoint copy
left a checkpoint of k − 1 beside a log of k rows: the resumed run then logged iteration k twice.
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
