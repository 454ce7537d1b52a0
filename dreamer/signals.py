"""Stop signals: SIGTERM and SIGINT end a run, or a sweep of runs, at a point of its choosing.

A scheduler, ``kill`` or Ctrl-C sends one of them; a run that stopped where it stood would lose
every step since its last checkpoint. :class:`StopSignals` records the signal instead, and the
loop that holds it decides where to stop (``dreamer.train``: at the end of the step, with a
checkpoint; ``dreamer.launch``: after passing it on to its runs and waiting for them).
"""
from __future__ import annotations

import signal
import threading


class StopSignals:
    """Within ``with``: SIGTERM and SIGINT set ``received`` (the signal) instead of ending the
    process, so that the loop can stop where it chooses; the first one restores the previous
    handlers, so a second stops the process as it would have. Only the main thread can take
    signals (elsewhere the default behaviour stays)."""

    SIGNALS = (signal.SIGTERM, signal.SIGINT)

    def __init__(self):
        self.received, self.previous = None, {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self.previous = {sig: signal.signal(sig, self._handle) for sig in self.SIGNALS}
        return self

    def _handle(self, signum, frame):
        self.received = signal.Signals(signum)
        self._restore()

    def _restore(self):
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)
        self.previous = {}

    def __exit__(self, *exc):
        self._restore()
