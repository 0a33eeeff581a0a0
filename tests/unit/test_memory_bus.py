import msgpack
import numpy as np
import pytest

from common import codec
from common.bus import memory_bus
from common.errors import ValidationError


def test_publish_subscribe_and_counting():
    bus = memory_bus()
    got = []
    bus.subscribe("kinbot/*/goal", "Goal", lambda m, k: got.append((k, m["x"])))
    bus.publish("kinbot/r1/goal", "Goal", {"x": 1.0, "y": 2.0})
    bus.transport.put("kinbot/r1/goal", b"\x93garbage")
    bus.transport.put("kinbot/r1/goal", codec.encode({"x": "no", "y": 1}))
    bus.publish("kinbot/r2/goal", "Goal", {"x": 3.0, "y": 2.0})
    assert got == [("kinbot/r1/goal", 1.0), ("kinbot/r2/goal", 3.0)]
    snap = bus.counters.snapshot()
    assert snap["rejected"] == 2 and snap["messages_in"] == 2 and snap["messages_out"] == 2


def test_publishing_an_invalid_message_is_our_bug():
    bus = memory_bus()
    with pytest.raises(ValidationError):
        bus.publish("kinbot/r1/goal", "Goal", {"x": float("nan"), "y": 0.0})


def test_callback_errors_are_counted_not_raised():
    bus = memory_bus()
    bus.subscribe("kinbot/r1/goal", "Goal", lambda m, k: 1 / 0)
    bus.publish("kinbot/r1/goal", "Goal", {"x": 1.0, "y": 2.0})
    assert bus.counters.snapshot()["errors"] == 1


def test_queryable_and_get():
    bus = memory_bus()

    def handler(req, key, params):
        return {
            "stamp_ns": 1,
            "site": "lab",
            "version": 3,
            "resolution_m": req["robot_radius_m"],
            "origin": [0.0, 0.0],
            "width": 2,
            "height": 1,
            "occ": np.zeros((1, 2), np.int8),
        }

    bus.queryable("kinbot/site/lab/map", "Map", handler, request_schema="MapRequest")
    (r,) = bus.get("kinbot/site/*/map", "Map", {"robot_radius_m": 0.5}, "MapRequest")
    assert r.error is None and r.msg["resolution_m"] == 0.5 and r.msg["occ"].shape == (1, 2)
    (r,) = bus.get("kinbot/site/lab/map", "Map")  # no payload: request defaults
    assert r.msg["resolution_m"] == 0.27
    (bad,) = bus.transport.get("kinbot/site/lab/map", msgpack.packb({"robot_radius_m": "x"}), 1)
    assert not bad.ok and b"MapRequest" in bad.payload


def test_liveliness_tokens():
    bus = memory_bus()
    t = bus.token("kinbot/r1/health/planner")
    assert bus.alive("kinbot/r1/health/*") == ["kinbot/r1/health/planner"]
    t.undeclare()
    assert bus.alive("kinbot/r1/health/*") == []


def test_a_stamp_far_ahead_of_the_clock_is_refused():
    import time

    bus = memory_bus()
    got = []
    bus.subscribe("kinbot/r1/goal", "Goal", lambda m, k: got.append(m["stamp_ns"]))
    now = time.time_ns()
    year = 365 * 24 * 3600 * 10**9
    for stamp in (now, now + year, 1):  # now, a year ahead, long ago (a replayed log)
        bus.transport.put("kinbot/r1/goal", codec.encode({"x": 1.0, "y": 2.0, "stamp_ns": stamp}))
    assert got == [now, 1]
    assert bus.counters.snapshot()["rejected_by_reason"] == {"stamp_ahead": 1}


def test_callback_errors_are_counted_by_kind():
    bus = memory_bus()
    bus.subscribe("kinbot/r1/goal", "Goal", lambda m, k: 1 / 0 if m["x"] else {}["y"])
    for x in (1.0, 0.0, 1.0):
        bus.publish("kinbot/r1/goal", "Goal", {"x": x, "y": 2.0})
    kinds = bus.counters.snapshot()["errors_by_kind"]
    assert kinds == {
        "subscriber kinbot/r1/goal: ZeroDivisionError": 2,
        "subscriber kinbot/r1/goal: KeyError": 1,
    }


def test_an_undeclared_subscription_or_queryable_gets_nothing_more():
    bus = memory_bus()
    got, kept = [], []
    sub = bus.subscribe_raw("kinbot/r1/goal", lambda k, p: got.append(p))
    bus.subscribe_raw("kinbot/r1/goal", lambda k, p: kept.append(p))
    q = bus.queryable("kinbot/r1/q", "Goal", lambda r, k, p: {"x": 1.0, "y": 0.0})
    bus.transport.put("kinbot/r1/goal", b"1")
    bus.undeclare(sub)
    bus.undeclare(q)
    bus.transport.put("kinbot/r1/goal", b"2")
    assert got == [b"1"] and kept == [b"1", b"2"]
    assert bus.get("kinbot/r1/q", "Goal") == []
