"""The router's refusal log: zenoh's access-control traces become one line per refused message;
the table zenoh computes when it caches a key's permissions and the allowed decisions are no
refusals; every other line passes unchanged."""

from __future__ import annotations

from common.acl_log import CACHED_KINDS, RefusalFilter

ACL = "zenoh::net::routing::interceptor::access_control"
SUBJECT = "Interface(lo)+CertCommonName(depth_capture)+Transport(Tls)+3518bd"


def trace(thread: int, text: str) -> bytes:
    return (
        f"\x1b[2m2026-12-17T19:38:59Z\x1b[0m TRACE rx-0 ThreadId({thread}) \x1b[2m{ACL}\x1b[0m: "
        f"{text}\n"
    ).encode()


def test_a_refused_put_is_one_plain_line_naming_the_user() -> None:
    f = RefusalFilter()
    out = f.line(
        trace(7, f"3518bd on {SUBJECT} is unauthorized to Put (ingress) on kinbot/r1/pose")
    )
    assert out == (
        b"access control refused Put (ingress) on kinbot/r1/pose for depth_capture (zid 3518bd)\n"
    )
    cached = f.line(
        trace(
            7, f"Using cached result: 3518bd on {SUBJECT} is unauthorized to Put (ingress) on k/x"
        )
    )
    assert cached is not None and b"refused Put (ingress) on k/x for depth_capture" in cached


def test_allowed_decisions_and_the_cache_table_are_dropped() -> None:
    f = RefusalFilter()
    assert (
        f.line(trace(3, f"3518bd on {SUBJECT} is authorized to Put (ingress) on kinbot/r1/scan"))
        is None
    )
    assert f.line(trace(3, "ACL (ingress): caching permissions for `kinbot/r1/scan` ...")) is None
    # the table: every message kind, allowed or not, none of them a message
    for _ in range(CACHED_KINDS):
        line = trace(
            3, f"3518bd on {SUBJECT} is unauthorized to Delete (ingress) on kinbot/r1/scan"
        )
        assert f.line(line) is None
    # another thread's refusal while a table is being written is still a refusal
    f.line(trace(3, "ACL (egress): caching permissions for `a/b` ..."))
    assert f.line(trace(4, f"3518bd on {SUBJECT} is unauthorized to Put (ingress) on a/b"))
    # after the table, the same thread's refusals count again
    for _ in range(CACHED_KINDS):
        f.line(trace(3, f"3518bd on {SUBJECT} is authorized to Put (egress) on a/b"))
    assert f.line(trace(3, f"3518bd on {SUBJECT} is unauthorized to Put (ingress) on a/b"))


def test_other_lines_pass_unchanged() -> None:
    f = RefusalFilter()
    for raw in [b"router listening on tls/127.0.0.1:7447\n", b"WARN zenoh_link_tls: handshake\n"]:
        assert f.line(raw) == raw
    note = trace(1, "abc did not match any configured ACL subject. Default permission `Deny`")
    assert f.line(note) is not None
