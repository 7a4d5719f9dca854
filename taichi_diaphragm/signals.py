"""SIGINT (Ctrl-C), SIGTERM and SIGHUP around the work of ``run`` and ``validate``, so that no
file is cut mid-write: a run stops at its next frame (:class:`RunSignals`), a block that
writes files ignores them (:class:`ignoring_signals`), and one that may simply stop
raises KeyboardInterrupt (:class:`interrupting_signals`). Handlers can be installed only
in the main thread; elsewhere each scope changes nothing."""
from __future__ import annotations

import os
import signal
import threading

#: what an interrupted run says, by the signal that stopped it
STOPPED_BY = {signal.SIGINT: "interrupted by the user (Ctrl-C)",
              signal.SIGTERM: "stopped by SIGTERM",
              getattr(signal, "SIGHUP", None): "stopped by SIGHUP (its terminal closed)"}
#: the signals a scope takes over (SIGHUP: a closed terminal or a dropped ssh session)
HANDLED = tuple(s for s in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None))
                if s is not None)


def note(text: str) -> None:
    """A line on stderr from a signal handler: one unbuffered write, which cannot clash
    with a print that the handler interrupted."""
    try:
        os.write(2, f"taichi-diaphragm: {text}\n".encode())
    except OSError:
        pass


class _SignalScope:
    """Installs :meth:`_handle` for SIGINT and SIGTERM on entry, and puts back the
    handlers it found on exit."""

    def __init__(self):
        self.signum: int | None = None  # the first signal that came
        self._previous: dict = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in HANDLED:
                self._previous[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)

    def _handle(self, signum, frame) -> None:
        raise NotImplementedError


class RunSignals(_SignalScope):
    """The signals while a run steps and writes.

    The first one only records itself (:attr:`signum`) and the loop stops at its next
    check, at most one health-check block later, so no file is cut mid-write. A later
    one while :attr:`state` is ``"stepping"`` stops at once (KeyboardInterrupt: the
    frames saved stay, the current block is lost); while a frame is written or the
    outputs are finalised (``"writing"``, ``"finalising"``) it is ignored, with a
    note on stderr."""

    def __init__(self):
        super().__init__()
        self.state = "writing"

    def _handle(self, signum, frame) -> None:
        if self.state == "finalising":
            note("finalising the outputs (please wait)")
        elif self.signum is None:
            self.signum = signum
            note(f"{STOPPED_BY.get(signum, 'stopped')}: stopping at the next frame "
                 "(press Ctrl-C again to stop at once)")
        elif self.state == "stepping":
            raise KeyboardInterrupt
        else:
            note("writing a frame, then stopping (please wait)")


class ignoring_signals(_SignalScope):
    """SIGINT and SIGTERM ignored, each with ``message`` on stderr, while the block writes
    files that must not be cut.

    ``until_exit``: the process ends once the block has (the command line's own
    process): at the end of the block the signals are ignored outright rather than
    given back to their earlier handlers, so that one in the interpreter's shutdown
    (Taichi's takes some tenths of a second after the last line is printed) cannot
    turn a command whose outputs are final into exit 143 or 129. Python gives its own
    handlers back to the default as it shuts down, but leaves an ignored signal so."""

    def __init__(self, message: str = "finalising the outputs (please wait)",
                 until_exit: bool = False):
        super().__init__()
        self.message = message
        self.until_exit = until_exit

    def __exit__(self, *exc) -> None:
        if self.until_exit:
            for s in self._previous:
                signal.signal(s, signal.SIG_IGN)
            self._previous.clear()
        super().__exit__(*exc)

    def _handle(self, signum, frame) -> None:
        note(self.message)


class interrupting_signals(_SignalScope):
    """SIGINT and SIGTERM raise KeyboardInterrupt at once while the block runs;
    :attr:`signum` says which came first."""

    def _handle(self, signum, frame) -> None:
        self.signum = self.signum or signum
        raise KeyboardInterrupt
