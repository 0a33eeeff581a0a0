"""Stopping a process group: the polite signal, SIGKILL after the budget, the children too."""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path

from common.procgroup import stop_group
from common.waiting import wait_until


def start(script: str) -> tuple[subprocess.Popen[str], str]:
    """`sh -c script` in its own group, once it printed its first line (returned)."""
    p = subprocess.Popen(
        ["sh", "-c", script], stdout=subprocess.PIPE, text=True, start_new_session=True
    )
    assert p.stdout is not None
    return p, p.stdout.readline().strip()


def gone(pid: int) -> bool:
    """Exited: no such process, or a zombie nobody reaped yet (no init reaps in a container)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] in "ZX"
    except FileNotFoundError:
        return True


def test_a_child_that_stops_on_sigterm_stopped_in_time():
    p, _ = start("echo ready; exec sleep 60")
    assert stop_group(p, 30.0) is True
    assert p.returncode == -signal.SIGTERM
    assert stop_group(p, 30.0) is True  # already stopped: nothing to do


def test_a_child_that_ignores_sigterm_is_killed_after_its_budget():
    p, _ = start("trap '' TERM; echo ready; while :; do sleep 0.01; done")
    assert stop_group(p, 0.05) is False
    assert p.returncode == -signal.SIGKILL


def test_what_the_child_started_stops_with_it():
    p, pid = start("sleep 60 & echo $!; wait")
    assert not gone(int(pid))
    assert stop_group(p, 30.0) is True
    assert wait_until(lambda: gone(int(pid)), 30.0)
