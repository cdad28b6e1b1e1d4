"""Interrupts (SIGINT, SIGTERM) that are never lost: a flag every long step checks, besides KeyboardInterrupt.

IPOPT swallows the KeyboardInterrupt a signal handler raises inside a solve (CasADi then reports
``NonIpopt_Exception_Thrown``), and one raised while CasADi converts its arguments can vanish. Under
:func:`watch` (the CLI's commands run under it) SIGINT and SIGTERM set a flag *and* raise KeyboardInterrupt;
:func:`check` re-raises it where the planner looks (after every NLP solve, between courses), so the
interrupt surfaces however the solver treated it.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, NoReturn

if TYPE_CHECKING:
    from types import FrameType

__all__ = ["watch", "requested", "check", "request", "clear"]

_flag = threading.Event()


def request() -> None:
    """Record an interrupt (what the handlers of :func:`watch` do, before raising KeyboardInterrupt)."""
    _flag.set()


def requested() -> bool:
    """True when an interrupt was recorded and not yet cleared."""
    return _flag.is_set()


def clear() -> None:
    """Forget a recorded interrupt."""
    _flag.clear()


def check(where: str = "") -> None:
    """Raise KeyboardInterrupt when an interrupt was recorded (``where`` names the place, for the message)."""
    if _flag.is_set():
        raise KeyboardInterrupt(f"interrupted{': ' + where if where else ''}")


@contextmanager
def watch() -> Iterator[None]:
    """For the duration: SIGINT (unless the shell set it to be ignored, as for a background job) and SIGTERM
    record an interrupt and raise KeyboardInterrupt. Outside the main thread it does nothing. The flag is
    cleared on entry and exit."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> NoReturn:  # noqa: ARG001
        _flag.set()
        raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")

    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        if sig == signal.SIGINT and signal.getsignal(sig) == signal.SIG_IGN:
            continue
        old[sig] = signal.signal(sig, handler)
    _flag.clear()
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
        _flag.clear()
