"""Stopping a child process together with whatever it started.

The child runs in its own process group (`subprocess.Popen(..., start_new_session=True)`), so a
signal to the group reaches its own children too: SIGTERM (or SIGINT) first, SIGKILL once the
stop budget is spent, and the child is always reaped.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
from typing import Any


def signal_group(proc: subprocess.Popen[Any], sig: int) -> None:
    """Send `sig` to the process group of `proc` (a group that is gone already is left be)."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, sig)


def reap_group(proc: subprocess.Popen[Any], timeout_s: float) -> bool:
    """Wait up to `timeout_s` for `proc` to exit, else SIGKILL its group; reaped either way.
    True if it exited within `timeout_s`."""
    try:
        proc.wait(max(0.0, timeout_s))
        return True
    except subprocess.TimeoutExpired:
        signal_group(proc, signal.SIGKILL)
        proc.wait()
        return False


def stop_group(proc: subprocess.Popen[Any], timeout_s: float, sig: int = signal.SIGTERM) -> bool:
    """`sig` to the group of `proc` if it still runs, up to `timeout_s` for it to exit, then
    SIGKILL. True if it stopped in time (or had exited already)."""
    if proc.poll() is None:
        signal_group(proc, sig)
    return reap_group(proc, timeout_s)
