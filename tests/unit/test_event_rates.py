"""What the obstacle watch and the motor gateway leave out of their streams: an unchanged clear
corridor and the travelled distance alone go out at a heartbeat, every other change at once."""

from __future__ import annotations

import logging
import time
from typing import Any

from common.bus import memory_bus
from common.service import Context
from services.motor_gateway.main import changes
from services.obstacle_watch.main import ObstacleWatchConfig, WatchService
from services.obstacle_watch.watch import Step
from tests.support import motor_state


def event(state: str, segment: int = 0) -> dict[str, Any]:
    blocked = state != "clear"
    return {
        "stamp_ns": time.time_ns(),
        "blocked": blocked,
        "distance_m": 0.6 if blocked else 2.5,
        "segment": segment,
        "points": 40 if blocked else 0,
        "state": state,
        "corridor": [],
        "blocking_points": [],
    }


def test_a_clear_corridor_goes_out_at_the_heartbeat_and_every_change_at_once():
    bus = memory_bus()
    sent: list[dict[str, Any]] = []
    bus.subscribe("kinbot/r1/obstacle", "ObstacleEvent", lambda m, _k: sent.append(m))
    svc = WatchService(
        ObstacleWatchConfig(event_rate_hz=10.0), Context("obstacle_watch", bus, logging.getLogger())
    )
    t = time.monotonic()  # apply() below takes the clock
    states = ["clear"] * 9 + ["blocked", "blocked", "clear", "clear"] + ["clear"] * 6
    segments = [0] * 16 + [1, 1, 1]
    out = []
    for i, (st, seg) in enumerate(zip(states, segments, strict=True)):
        if svc.due(Step(event(st, seg)), t + i * 0.034):  # frames at ~30 Hz
            out.append((i, st, seg))
    # the first clear, then one every 0.1 s; blocked frames each; the first clear after them;
    # a new segment at once
    assert out == [
        (0, "clear", 0),
        (3, "clear", 0),
        (6, "clear", 0),
        (9, "blocked", 0),
        (10, "blocked", 0),
        (11, "clear", 0),
        (14, "clear", 0),
        (16, "clear", 1),
    ]
    # apply() publishes what is due and counts the rest
    svc.apply(Step(event("clear", 1)))
    svc.apply(Step(event("blocked", 1)))
    assert [m["state"] for m in sent] == ["blocked"] and svc.stats()["clear_events_held"] == 1


def test_the_travelled_distance_alone_does_not_publish_a_motor_state():
    got: list[dict[str, Any]] = []
    on_state = changes(got.append)
    moving = motor_state(3, "moving", target=100)
    on_state(moving)
    for cm in (10, 20, 30):
        on_state({**moving, "travelled": cm, "stamp_ns": time.time_ns()})
    on_state({**moving, "travelled": 100, "state": "done"})
    on_state({**moving, "travelled": 100, "state": "done", "link_ok": False})
    assert [(m["state"], m["travelled"], m["link_ok"]) for m in got] == [
        ("moving", 0, True),
        ("done", 100, True),
        ("done", 100, False),
    ]
