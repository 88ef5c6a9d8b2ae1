"""Shared behaviour of the command-line entry points: errors a user can act on."""

from __future__ import annotations

import os
import sys
import traceback
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")

# Errors caused by input (configs, files). Their messages name the problem and the fix, so the
# user sees the message alone and exit status 2; MLNAV_DEBUG=1 shows the traceback too.
USER_ERRORS: tuple[type[BaseException], ...] = (ValueError, FileNotFoundError)


def run_stage(fn: Callable[[], T]) -> T:
    """Run a pipeline stage; a bad input ends it with its message and exit status 2."""
    try:
        return fn()
    except USER_ERRORS as e:
        if os.environ.get("MLNAV_DEBUG"):
            traceback.print_exc()
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
