"""An attacker on the link of tests/netns.py: a zenoh client session over TLS in the attacker
namespace, with a given client config (a certificate of the deployment's CA, of another CA, or
none), putting on keys and asking queries; listeners beside the routers say what reached them.

    heard = attack(link, out, "tls/10.77.0.1:7448", client_path(secrets, "operator"),
                   [Listener("robot", client_path(secrets, "recorder"), LOCAL, keys=[goal, cmd])],
                   keys=[goal, cmd], control=[goal])
    heard is None      -> the attacker could not open a session at all
    heard[goal]        -> how many of its puts on that key a listener received

`queries` are asked instead of put (a map patch is a query to the map store); a listener with
`queries` answers them with a queryable and counts each one that reaches it. Each listener logs in
with the certificate of a user that may receive those keys (the robot's recorder subscribes to
everything; the map store answers map queries).

A refused key is never heard; to know that long enough was waited, `control` are keys the
attacker may use: its puts and queries on them and on the others alternate, and the count is
taken once every `control` key was heard `rounds` times.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from common.waiting import wait_until
from tests.netns import Link
from tests.support import PY, Proc

# a refused session retries until its connect timeout (10 s in the client template): give up
# after 2 s, far longer than a TLS handshake on the link takes
GIVE_UP = "connect/timeout_ms:2000"


@dataclass
class Listener:
    role: str  # its namespace
    config: Path  # its client config (its user's certificate)
    connect: str  # its router's endpoint in that namespace
    keys: list[str] = field(default_factory=list)  # subscribed
    queries: list[str] = field(default_factory=list)  # answered


def _client(link: Link, role: str, log: Path, args: list[str]) -> Proc:
    return Proc(link.exec(role, [PY, "-m", "tests.netns_client", *args]), log)


def _opened(p: Proc, timeout_s: float) -> bool:
    """True once `p` says it connected, False once refused (or it exited)."""
    seen = lambda: "connected" in p.output() or "refused" in p.output() or p.p.poll() is not None  # noqa: E731
    assert wait_until(seen, timeout_s), p.output()
    return "connected" in p.output()


def _flags(keys: Sequence[str], queries: Sequence[str]) -> list[str]:
    return [a for k in keys for a in ("-k", k)] + [a for q in queries for a in ("-q", q)]


def attack(
    link: Link,
    out: Path,
    endpoint: str,
    config: Path,
    listeners: Sequence[Listener],
    keys: Sequence[str] = (),
    queries: Sequence[str] = (),
    cfg: Sequence[str] = (),
    control: Sequence[str] = (),
    rounds: int = 5,
    timeout_s: float = 60.0,
) -> dict[str, int] | None:
    rxs: list[Proc] = []
    tx = None
    try:
        for n, ls in enumerate(listeners):
            argv = ["listen", "--config", str(ls.config), "--connect", ls.connect]
            argv += _flags(ls.keys, ls.queries)
            rxs.append(_client(link, ls.role, out / f"listener{n}.log", argv))
        for rx in rxs:
            rx.wait_for("listening", timeout_s)
        overrides = [a for c in [GIVE_UP, *cfg] for a in ("--cfg", c)]
        argv = ["put", "--config", str(config), "--connect", endpoint, *overrides]
        tx = _client(link, "attacker", out / "attacker.log", [*argv, *_flags(keys, queries)])
        if not _opened(tx, timeout_s):
            return None
        heard = lambda: "".join(rx.output() for rx in rxs)  # noqa: E731
        enough = lambda: all(heard().count(f"heard {k}\n") >= rounds for k in control)  # noqa: E731
        assert wait_until(enough, timeout_s), (heard()[-2000:], tx.output()[-2000:])
        text = heard()
        return {k: text.count(f"heard {k}\n") for k in [*keys, *queries]}
    finally:
        if tx is not None:
            tx.stop()
        for rx in rxs:
            rx.stop()
