"""Shared behaviour of the command-line entry points: errors a user can act on."""

from __future__ import annotations

import os
import shlex
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TypeVar

T = TypeVar("T")

# Errors caused by input (configs, files). Their messages name the problem and the fix, so the
# user sees the message alone and exit status 2; MLNAV_DEBUG=1 shows the traceback too.
USER_ERRORS: tuple[type[BaseException], ...] = (ValueError, FileNotFoundError)


def run_stage(fn: Callable[[], T], resumable: bool = False) -> T:
    """Run a pipeline stage; a bad input ends it with its message and exit status 2.

    ``resumable``: the stage keeps its finished work and the same command resumes it. Then
    SIGINT (Ctrl-C) and SIGTERM stop it cleanly (its pools stop their workers) with one line
    saying so and exit status 128 + the signal number; a second signal exits at once.
    """
    try:
        if not resumable:
            return fn()
        with _interrupts_raise() as received:
            try:
                return fn()
            except KeyboardInterrupt:
                if not received:  # a KeyboardInterrupt raised by other means
                    received.append(signal.SIGINT)
        print(
            f"interrupted ({signal.Signals(received[0]).name}): finished work is kept; "
            f"run the same command again to resume: {_command_line()}",
            file=sys.stderr,
        )
        raise SystemExit(128 + int(received[0]))
    except USER_ERRORS as e:
        if os.environ.get("MLNAV_DEBUG"):
            traceback.print_exc()
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


@contextmanager
def _interrupts_raise() -> Iterator[list[int]]:
    """In this block the first SIGINT or SIGTERM raises KeyboardInterrupt (its number is
    appended to the yielded list); a second one ends the process at once. Main thread only."""
    received: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield received
        return

    def handler(signum: int, frame: object) -> None:
        if received:
            os._exit(128 + signum)
        received.append(signum)
        raise KeyboardInterrupt

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield received
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _command_line() -> str:
    """The command that started this process, as typed (``python -m <module> <args>``)."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    if spec is not None and spec.name:
        return shlex.join(["python", "-m", spec.name.removesuffix(".__main__"), *sys.argv[1:]])
    return shlex.join(["python", *sys.argv])
