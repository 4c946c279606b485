"""How long work stops on Ctrl-C and SIGTERM: at its next safe point, not wherever it is.

Python turns SIGINT into a KeyboardInterrupt raised wherever the interpreter is; when that is a
weakref callback or a finaliser, Python prints "Exception ignored" and carries on, so long work
that relied on it could ignore a Ctrl-C. :class:`StopRequest` instead sets a flag the work's
loop checks between episodes (a run checkpoints, a recording closes its file, a grid starts no
more runs); a second signal stops at once.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable
from typing import Any, Protocol


class Flag(Protocol):
    """What :class:`StopRequest` sets: a ``threading`` or ``multiprocessing`` event, or the
    driver's view of a grid's channel on Ray."""

    def is_set(self) -> bool: ...

    def set(self) -> None: ...


class StopRequest:
    """SIGINT or SIGTERM while in this context: the first sets ``flag`` (``requested``) and
    calls ``on_stop``; a second calls ``on_kill`` and raises KeyboardInterrupt at once. The
    previous handlers come back on exit. Outside the main thread (a Ray worker's thread) no
    handler can be set, and the flag is only set by whoever shares it."""

    def __init__(self, flag: Flag | None = None) -> None:
        self.flag: Flag = flag if flag is not None else threading.Event()
        self.on_stop: Callable[[], object] = lambda: None
        self.on_kill: Callable[[], object] = lambda: None
        self._old: dict[int, Any] = {}

    @property
    def requested(self) -> bool:
        return self.flag.is_set()

    def __enter__(self) -> StopRequest:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(ValueError):  # not the main thread: no handler
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        if self.flag.is_set():
            self.on_kill()
            raise KeyboardInterrupt
        self.flag.set()
        self.on_stop()

    def __exit__(self, *exc) -> None:
        for sig, handler in self._old.items():
            signal.signal(sig, handler)
