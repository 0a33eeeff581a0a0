"""The typed bus over a real loopback router."""

import math
import threading

import msgpack
import numpy as np
import pytest

from common import codec, schemas
from tests.support import open_bus, sync, wait_until


def _same(a, b):
    if isinstance(a, np.ndarray):
        return (
            isinstance(b, np.ndarray)
            and a.dtype == b.dtype
            and np.array_equal(a, b, equal_nan=True)
        )
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(map(_same, a, b))
    return a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b))


def test_every_schema_example_round_trips_through_the_router(router, bus):
    rx = open_bus(router)
    got: list = []
    lock = threading.Lock()
    try:
        for name in schemas.names():
            rx.subscribe(
                f"test/rt/{name}",
                name,
                lambda m, k: (lock.acquire(), got.append((k, m)), lock.release()),
            )
        sent = []
        sync(bus, rx)
        for name in schemas.names():
            for ex in schemas.get(name).examples():
                bus.publish(f"test/rt/{name}", name, ex)
                sent.append((f"test/rt/{name}", ex))
        assert wait_until(lambda: len(got) >= len(sent))
        for (k1, m1), (k2, m2) in zip(
            sorted(sent, key=lambda s: s[0]), sorted(got, key=lambda s: s[0]), strict=True
        ):
            assert k1 == k2 and _same(m1, m2), k1
    finally:
        rx.close()


BAD = {
    "random bytes": bytes(np.random.default_rng(1).integers(0, 256, 200, dtype=np.uint8)),
    "truncated msgpack": codec.encode({"stamp_ns": 1, "kind": "forward", "magnitude": 10})[:-3],
    "wrong types": codec.encode({"kind": "forward", "magnitude": "ten"}),
    "missing fields": codec.encode({"magnitude": 10}),
    "nan": msgpack.packb({"kind": "forward", "magnitude": 10, "stamp_ns": 1, "x": math.nan}),
    "oversized array": msgpack.packb(
        {
            "kind": "forward",
            "a": msgpack.ExtType(1, b"\x03<u2\x02" + (60000).to_bytes(4, "little") * 2),
        }
    ),
}


def test_bad_payloads_are_counted_and_the_subscriber_keeps_working(router, bus):
    rx = open_bus(router)
    good = []
    try:
        rx.subscribe("kinbot/r1/motor/cmd", "MotionCommand", lambda m, k: good.append(m["id"]))
        sync(bus, rx)
        for i, payload in enumerate(BAD.values()):
            bus.transport.put("kinbot/r1/motor/cmd", payload)
            bus.publish(
                "kinbot/r1/motor/cmd", "MotionCommand", {"id": i, "kind": "forward", "magnitude": 5}
            )
        assert wait_until(lambda: len(good) == len(BAD))
        assert good == list(range(len(BAD)))
        snap = rx.counters.snapshot()
        assert snap["rejected"] == len(BAD)
        assert snap["rejected_by_reason"].get("codec", 0) >= 3
        assert snap["rejected_by_reason"].get("schema", 0) >= 2
    finally:
        rx.close()


def test_queryable_errors_reach_the_caller(router, bus):
    srv = open_bus(router)
    try:
        srv.queryable(
            "kinbot/site/t/plan", "Path", lambda req, k, p: 1 / 0, request_schema="PlanRequest"
        )
        assert wait_until(lambda: bus.get("kinbot/site/t/plan", "Path", timeout_s=0.5))
        (r,) = bus.get(
            "kinbot/site/t/plan", "Path", {"start": [0, 0], "goal": [1, 1]}, "PlanRequest"
        )
        assert r.msg is None and "internal error" in r.error
        (r,) = bus.get("kinbot/site/t/plan", "Path")
        assert r.msg is None and "PlanRequest" in r.error
    finally:
        srv.close()


@pytest.mark.parametrize("robot", ["r1", "r2"])
def test_robot_scoped_keys(robot):
    from common.bus import memory_bus

    assert memory_bus(robot).key("odom") == f"kinbot/{robot}/odom"


def test_an_undeclared_zenoh_subscription_gets_nothing_more(router, bus):
    rx = open_bus(router)
    gone, kept = [], []
    try:
        sub = rx.subscribe_raw("test/undeclare", lambda k, p: gone.append(p))
        rx.subscribe_raw("test/undeclare", lambda k, p: kept.append(p))
        sync(bus, rx)
        bus.transport.put("test/undeclare", b"1")
        assert wait_until(lambda: gone == [b"1"] and kept == [b"1"])
        rx.undeclare(sub)
        bus.transport.put("test/undeclare", b"2")
        assert wait_until(lambda: kept == [b"1", b"2"])
        assert gone == [b"1"]
    finally:
        rx.close()
