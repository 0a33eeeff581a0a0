"""An attacker on the link of tests/netns.py: a zenoh client session in the attacker namespace,
with given credentials (or none), putting on keys; a subscriber on the robot side says what
reached it.

    heard = attack(link, out, ROBOT_LAN, ["kinbot/r1/goal", "kinbot/r1/motor/cmd"],
                   login=("operator", password), control="kinbot/r1/goal")
    heard is None            -> the attacker could not open a session at all
    heard["kinbot/r1/goal"]  -> how many of its puts on that key the robot side received

`queries` are asked instead of put (a map patch is a query to the map store); the robot side
answers them with a queryable and counts each one that reaches it.

The robot side's subscriber logs in to the robot router's local endpoint as `listener` (a user
of deploy/zenoh/clients/). A key that is refused is never heard; to know that long enough was
waited, `control` is a key the attacker may put: its puts and the others' alternate, and the
count is taken once `control` was heard `rounds` times.
"""

from __future__ import annotations

from pathlib import Path

from common.waiting import wait_until
from tests.netns import Link
from tests.support import PY, Proc

CLIENTS = "deploy/zenoh/clients"


def _client(link: Link, role: str, log: Path, args: list[str]) -> Proc:
    return Proc(link.exec(role, [PY, "-m", "tests.netns_client", *args]), log)


def _opened(p: Proc, timeout_s: float) -> bool:
    """True once `p` says it connected, False once refused (or it exited)."""
    seen = lambda: "connected" in p.output() or "refused" in p.output() or p.p.poll() is not None  # noqa: E731
    assert wait_until(seen, timeout_s), p.output()
    return "connected" in p.output()


def attack(
    link: Link,
    out: Path,
    endpoint: str,
    keys: list[str],
    login: tuple[str, str] | None = None,
    queries: list[str] | tuple[str, ...] = (),
    control: str | None = None,
    listener: str = "tools",
    rounds: int = 5,
    timeout_s: float = 60.0,
) -> dict[str, int] | None:
    ks = [a for k in keys for a in ("-k", k)] + [a for q in queries for a in ("-q", q)]
    rx = _client(
        link,
        "robot",
        out / "listener.log",
        ["listen", "--config", f"{CLIENTS}/{listener}.json5", *ks],
    )
    # a refused session retries until its connect timeout (10 s in client.json5): give up
    # after 2 s, far longer than a login on the link takes
    cfg = ["--cfg", "connect/timeout_ms:2000"]
    if login is not None:
        user, password = login
        cfg = ["--cfg", f"transport/auth/usrpwd/user:{user}"]
        cfg += ["--cfg", f"transport/auth/usrpwd/password:{password}"]
    tx = None
    try:
        rx.wait_for("listening", timeout_s)
        tx = _client(
            link, "attacker", out / "attacker.log", ["put", "--connect", endpoint, *cfg, *ks]
        )
        if not _opened(tx, timeout_s):
            return None
        if control is not None:
            enough = lambda: rx.output().count(f"heard {control}\n") >= rounds  # noqa: E731
            assert wait_until(enough, timeout_s), (rx.output()[-2000:], tx.output()[-2000:])
        heard = rx.output()
        return {k: heard.count(f"heard {k}\n") for k in [*keys, *queries]}
    finally:
        if tx is not None:
            tx.stop()
        rx.stop()
