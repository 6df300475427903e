"""Ctrl-C at a consistent point: a training loop that is interrupted mid-step cannot save a state to resume from.

:class:`DeferredInterrupt` replaces Python's SIGINT handler (only its default one, only in the main thread)
by one that notes the signal; the loop calls :meth:`DeferredInterrupt.check` where its state is consistent
(after a whole optimizer step, EMA update and step counter) and the ``KeyboardInterrupt`` is raised there, so
the in-progress checkpoint written on the interrupt continues to the weights of an uninterrupted run.
:meth:`DeferredInterrupt.restore` puts the previous handler back. A second Ctrl-C before the next check
interrupts at once (a step that never ends is still interruptible).
"""

from __future__ import annotations

import signal
import threading


class DeferredInterrupt:
    def __init__(self):
        self.pending = False
        self.previous = None
        if threading.current_thread() is threading.main_thread() and \
                signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            self.previous = signal.signal(signal.SIGINT, self._note)

    def _note(self, signum, frame) -> None:
        if self.pending:  # the second Ctrl-C: now
            raise KeyboardInterrupt
        self.pending = True

    def check(self) -> None:
        """Raise the deferred ``KeyboardInterrupt`` here, if one arrived."""
        if self.pending:
            self.pending = False
            raise KeyboardInterrupt

    def restore(self) -> None:
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)
            self.previous = None
