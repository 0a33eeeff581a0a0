"""Network namespaces for the split deployment's tests: robot, offboard and attacker on one link.

    with Link() as link:                       # or: reason = unavailable(); pytest.skip(reason)
        Proc(link.exec("robot", [PY, "-m", ...]), log)   # a process group inside a namespace
        link.set_up("robot", False)            # cut the robot's side of the link
        link.run_in("offboard", fn)            # fn's sockets are opened inside that namespace

A hub namespace holds a Linux bridge; robot, offboard and attacker each get a veth into it
(and what runs in one, a /dev/shm of its own),
named `link0` inside, with an address of 10.77.0.0/24 (ADDRESSES) and loopback up. Every name
carries a random tag, so parallel runs never collide, and nothing is added to the host's own
network (the tests give the launchers addresses, so no name needs resolving). `close()` (also
on an exception, or SIGTERM while inside `with`: then the signal goes on to do what it would
have) deletes the namespaces.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import threading
from collections.abc import Callable
from types import FrameType, TracebackType
from typing import TypeVar

ROLES = ("robot", "offboard", "attacker")
ADDRESSES = {"robot": "10.77.0.1", "offboard": "10.77.0.2", "attacker": "10.77.0.3"}
PREFIX_LEN = 24
LINK = "link0"  # each namespace's interface on the link
CLONE_NEWNET = 0x40000000

T = TypeVar("T")


def ip(*args: str) -> None:
    """Run `ip ARGS`; a failure raises with ip's own message."""
    r = subprocess.run(["ip", *args], capture_output=True, text=True)
    if r.returncode != 0:
        raise OSError(f"ip {' '.join(args)}: {r.stderr.strip() or r.returncode}")


def unavailable() -> str | None:
    """Why this machine cannot run the namespace tests, or None when it can."""
    if not sys.platform.startswith("linux"):
        return "network namespaces need Linux"
    if shutil.which("ip") is None:
        return "no `ip` command (Debian package iproute2; deploy/setup.sh installs it)"
    if os.geteuid() != 0:
        return "network namespaces need root (CAP_NET_ADMIN and CAP_SYS_ADMIN)"
    probe = f"kinbot-probe-{secrets.token_hex(4)}"
    try:
        ip("netns", "add", probe)
    except OSError as e:
        return f"cannot create a network namespace: {e}"
    with contextlib.suppress(OSError):
        ip("netns", "del", probe)
    return None


class Link:
    """Three namespaces on one bridged link; always `close()` it (or use `with`)."""

    def __init__(self, roles: tuple[str, ...] = ROLES) -> None:
        """`roles`: the namespaces (default robot, offboard, attacker); a role not in ADDRESSES
        (a fleet's robot1, robot2, ...) gets 10.77.0.<11 + its index>."""
        self.tag = secrets.token_hex(4)  # 8 hex digits: interface names stay under 16 chars
        self.hub = f"kinbot-{self.tag}-hub"
        self.names = {role: f"kinbot-{self.tag}-{role}" for role in roles}
        self.addresses = {
            role: ADDRESSES.get(role, f"10.77.0.{11 + i}") for i, role in enumerate(roles)
        }
        self._created: list[str] = []
        self._old_term: Callable[[int, FrameType | None], object] | int | None = None
        self._terminated = False

    def ns(self, role: str) -> str:
        return self.names[role]

    def exec(self, role: str, argv: list[str]) -> list[str]:
        """`argv` run inside `role`'s namespace, with a /dev/shm of its own (ip, unshare and sh
        exec() in turn: the pid stays the command's). Two machines share no memory: on one
        /dev/shm the routers of two namespaces would pass large messages (depth frames) by
        shared memory instead of over the link."""
        shm = 'mount -t tmpfs -o size=512m tmpfs /dev/shm && exec "$@"'
        own_shm = ["unshare", "--mount", "--propagation", "private", "sh", "-c", shm, "sh"]
        return ["ip", "netns", "exec", self.names[role], *own_shm, *argv]

    def create(self) -> None:
        ip("netns", "add", self.hub)
        self._created.append(self.hub)
        ip("-n", self.hub, "link", "add", "br0", "type", "bridge")
        ip("-n", self.hub, "link", "set", "br0", "up")
        for i, (role, name) in enumerate(self.names.items()):
            ip("netns", "add", name)
            self._created.append(name)
            ip("-n", name, "link", "set", "lo", "up")
            # both ends are created inside the hub, then one moves: no name in the host's table
            port = f"p{i}{self.tag}"
            ip("-n", self.hub, "link", "add", port, "type", "veth", "peer", "name", LINK)
            ip("-n", self.hub, "link", "set", LINK, "netns", name)
            ip("-n", self.hub, "link", "set", port, "master", "br0", "up")
            ip("-n", name, "addr", "add", f"{self.addresses[role]}/{PREFIX_LEN}", "dev", LINK)
            ip("-n", name, "link", "set", LINK, "up")

    def set_up(self, role: str, up: bool) -> None:
        """Bring `role`'s end of the link up or down (a cable pulled, no packet passes)."""
        ip("-n", self.names[role], "link", "set", LINK, "up" if up else "down")

    def bytes_sent(self, role: str) -> tuple[int, int]:
        """(sent, received) bytes on `role`'s end of the link so far (its interface counters:
        everything that crossed, TLS and TCP included)."""
        r = subprocess.run(
            ["ip", "-n", self.names[role], "-j", "-s", "link", "show", LINK],
            capture_output=True,
            text=True,
            check=True,
        )
        stats = json.loads(r.stdout)[0]["stats64"]
        return int(stats["tx"]["bytes"]), int(stats["rx"]["bytes"])

    def run_in(self, role: str, fn: Callable[[], T]) -> T:
        """fn() on a thread that joined `role`'s network namespace: the sockets it opens live
        there (setns moves only the calling thread), so the test can reach loopback services of
        that namespace without a process of its own."""
        out: list[T] = []
        err: list[BaseException] = []

        def body() -> None:
            try:
                libc = ctypes.CDLL(None, use_errno=True)
                with open(f"/run/netns/{self.names[role]}") as f:
                    if libc.setns(f.fileno(), CLONE_NEWNET) != 0:
                        raise OSError(ctypes.get_errno(), "setns failed")
                out.append(fn())
            except BaseException as e:  # noqa: BLE001 - handed to the caller's thread
                err.append(e)

        t = threading.Thread(target=body, name=f"netns-{role}")
        t.start()
        t.join()
        if err:
            raise err[0]
        return out[0]

    def close(self) -> None:
        for name in reversed(self._created):
            subprocess.run(["ip", "netns", "del", name], capture_output=True)
        self._created.clear()

    def __enter__(self) -> Link:
        if threading.current_thread() is threading.main_thread():
            # a SIGTERM to the test run unwinds through __exit__ instead of leaving namespaces
            self._old_term = signal.signal(signal.SIGTERM, self._on_term)
        try:
            self.create()
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            self.close()
        finally:
            if self._old_term is not None:
                signal.signal(signal.SIGTERM, self._old_term)
                self._old_term = None
            if self._terminated:  # namespaces gone: now what SIGTERM would have done
                os.kill(os.getpid(), signal.SIGTERM)

    def _on_term(self, signum: int, _frame: FrameType | None) -> None:
        self._terminated = True
        raise SystemExit(128 + signum)
