"""Worker processes of the local pools (dataset shards, Monte Carlo trials): they die with
their parent and leave interrupts to it.

A pool worker whose parent is killed would otherwise be reparented and keep working (writing
shards nobody collects); one that catches Ctrl-C itself prints its own traceback beside the
parent's. So every pool worker calls :func:`init_worker` first, which

- ignores SIGINT: a terminal sends Ctrl-C to the whole process group, and the parent alone
  stops the run (:func:`mlnav.cli.run_stage` with ``resumable=True``) and its pool;
- on Linux, asks the kernel for SIGKILL when its parent dies (``prctl(PR_SET_PDEATHSIG)``);
- everywhere, watches the pipe that ``multiprocessing`` keeps to the parent and exits when it
  closes: the fallback where prctl is missing, and for a parent that died before the call.

The parent starts its workers inside :func:`sigint_ignored`, so they ignore Ctrl-C from their
first instruction (before :func:`init_worker` runs), and stops them with :func:`stop_executor`.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def init_worker() -> None:
    """Make this pool worker ignore Ctrl-C and die with its parent (see the module doc)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _kill_me_with_parent()
    _exit_with_parent()


def _kill_me_with_parent() -> None:
    """Linux: the kernel sends this process SIGKILL when its parent exits."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL))


def _exit_with_parent() -> None:
    """Any platform: a daemon thread ends this process once its multiprocessing parent exits."""
    import multiprocessing as mp

    parent = mp.parent_process()
    if parent is None:  # not a multiprocessing child
        return
    if not parent.is_alive():
        os._exit(1)
    watch = threading.Thread(target=_wait_and_exit, args=(parent,), name="exit-with-parent")
    watch.daemon = True
    watch.start()


def _wait_and_exit(parent: Any) -> None:
    parent.join()  # returns once the parent's end of the pipe is closed: it has exited
    os._exit(1)


@contextlib.contextmanager
def sigint_ignored() -> Iterator[None]:
    """Ignore SIGINT in this block: processes started in it inherit the setting (the parent's
    own Ctrl-C handling is back afterwards). A no-op outside the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def stop_executor(pool: Any) -> None:
    """Stop a :class:`concurrent.futures.ProcessPoolExecutor` now: cancel the queued work and
    kill the running workers (``shutdown`` alone waits for them to finish their tasks; the
    executor has no public terminate before Python 3.14)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        with contextlib.suppress(Exception):
            p.kill()
    pool.shutdown(wait=True)
