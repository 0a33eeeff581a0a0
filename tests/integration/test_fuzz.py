"""Hostile input against the real stack: every key a node subscribes to or answers (read from
the process graph, so a new key is fuzzed without editing this file) gets a few hundred
generated messages (tests/fuzz.py: valid at the edges, invalid, random bytes, truncated msgpack)
over a plain zenoh session. Afterwards every node is alive, its stats count what it refused, and
a normal message of each key still does its job, up to a goal the robot drives to.

The stack is the all-in-one profile in the simulator on a loopback router, started once for the
module; the robot may be driven anywhere by fuzzed commands and is teleported back before the
checks.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import aiohttp
import numpy as np
import pytest

from common import codec, schemas
from common.bus import Bus
from common.errors import MessageError
from common.recording import iter_recording
from evaluation.demo.mission import MissionSpec, stack_for
from services.launch.bringup import Stack
from services.launch.graph import fill as fill_key
from services.sim.frames import Rigid2D
from tests import fuzz
from tests.support import free_port, open_bus, wait_until

pytestmark = pytest.mark.slow

PER_KIND = {"valid": 80, "invalid": 80, "random": 30, "truncated": 30}  # per subscribed key
PER_KIND_QUERY = {"valid": 15, "invalid": 30, "random": 10, "truncated": 10}  # per queryable
START_WORLD = (1.0, 0.8, 0.0)  # worlds/default.yaml start_pose (m, m, rad)
GOAL_WORLD = (2.6, 0.8)  # 1.6 m ahead along the free corridor of the default site
REFUSED = ("invalid", "random", "truncated")


@dataclass
class Fuzzed:
    stack: Stack
    bus: Bus
    values: dict[str, str]
    recording: Path
    to_map: Rigid2D
    sent: dict[str, dict[str, int]] = field(default_factory=dict)  # key -> kind -> count
    before: dict[str, dict[str, Any]] = field(default_factory=dict)  # node -> stats
    after: dict[str, dict[str, Any]] = field(default_factory=dict)
    expected: dict[str, int] = field(default_factory=dict)  # node -> refusals it must count
    took_s: dict[str, float] = field(default_factory=dict)  # key -> time to send its batch


def inputs(stack: Stack, values: dict[str, str]) -> dict[tuple[str, bool], tuple[str, list[str]]]:
    """(key, a query?) -> (schema of what is sent, nodes that take it) from the graph. A key
    both subscribed to and answered (nav/state) is fuzzed both ways, each counted by its own."""
    out: dict[tuple[str, bool], tuple[str, list[str]]] = {}
    for node in stack.graph.nodes.values():
        capped = {f for k in node.input_hz for f in fill_key(k, values)}
        for key, sch in node.keys("subscribes", values).items():
            if sch == "*":  # the recorder takes everything: it is fuzzed by every key
                continue
            takers = out.setdefault((key, False), (sch, []))[1]
            # of an input a node takes at a capped rate (input_hz) zenoh drops most before the
            # node sees them: fuzzed all the same, not counted
            if key not in capped:
                takers.append(node.name)
        for key in node.keys("answers", values):
            req = schemas.for_key(key, query=True)
            out.setdefault((key, True), (req.name if req else "", []))[1].append(node.name)
    return out


def stats(bus: Bus, node: str) -> dict[str, Any] | None:
    replies = bus.get(f"kinbot/{bus.robot}/{node}/stats", "Stats", timeout_s=5.0)
    for r in replies:
        if r.msg is not None:
            return r.msg
    print(f"no stats from {node}: {replies}")
    return None


def payloads(name: str, query: bool, seed: int) -> dict[str, list[bytes]]:
    per = PER_KIND_QUERY if query else PER_KIND
    if not name:  # a queryable that takes no request: only junk payloads
        return {"random": fuzz.random_bytes(per["random"], seed)}
    out = {
        "valid": [codec.encode(m) for m in fuzz.valid(name, per["valid"], seed)],
        "invalid": [codec.encode(m) for _w, m in fuzz.invalid(name, per["invalid"], seed)],
        "random": fuzz.random_bytes(per["random"], seed),
        "truncated": fuzz.truncated(name, per["truncated"], seed),
    }
    if name == "DepthFrame":  # a coherent frame of the largest size the schema allows
        big = schemas.get(name).examples()[0]
        w = big["width"] = big["height"] = 2048
        big.update(cx=w / 2, cy=w / 2, stamp_ns=time.time_ns())
        for fill in (1500, 0, 65535):
            big["depth_mm"] = np.full((w, w), fill, np.uint16)
            out["valid"].append(codec.encode(big))
    return out


def send(bus: Bus, key: str, query: bool, batch: dict[str, list[bytes]]) -> dict[str, int]:
    count: dict[str, int] = {}
    for kind, datas in batch.items():
        for data in datas:
            if query:
                bus.transport.get(key, data, 5.0)
            else:
                bus.transport.put(key, data)
        count[kind] = len(datas)
    return count


@contextlib.contextmanager
def a_console_page(port: int) -> Iterator[None]:
    """A console page held open (the console takes obstacle events only while one is)."""
    stop, opened = threading.Event(), threading.Event()

    async def hold() -> None:
        url = f"http://127.0.0.1:{port}/ws"
        async with aiohttp.ClientSession() as http, http.ws_connect(url) as ws:
            opened.set()
            while not stop.is_set():
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(ws.receive(), 0.2)

    t = threading.Thread(target=lambda: asyncio.run(hold()), name="console-page", daemon=True)
    t.start()
    assert opened.wait(30), "the console's page did not open"
    try:
        yield
    finally:
        stop.set()
        t.join(5)


@pytest.fixture(scope="module")
def fuzzed(site_map: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Fuzzed]:
    tmp = tmp_path_factory.mktemp("fuzz")
    router = f"tcp/127.0.0.1:{free_port()}"
    spec = MissionSpec(map_dir=site_map, out_dir=tmp, world="worlds/default.yaml", quiet=True)
    spec.console_port = free_port()
    log = open(tmp / "stack.log", "w")
    mcap = tmp / "fuzz.mcap"
    stack = stack_for(spec, router, mcap, tmp / "state", log)
    bus: Bus | None = None
    try:
        stack.start()
        stack.wait_ready(240)
        bus = open_bus(router)
        values = stack.readiness.values
        f = Fuzzed(stack, bus, values, mcap, Rigid2D.world_to_map(site_map))
        f.before = {n: stats(bus, n) or {} for n in stack.graph.nodes if n != "router"}

        def counted() -> bool:  # every refusal reached its node's counters
            f.after = {n: stats(bus, n) or {} for n in f.before}
            return all(rejected(f, n) >= want for n, want in f.expected.items())

        with a_console_page(spec.console_port):
            for i, ((key, query), (sch, nodes)) in enumerate(sorted(inputs(stack, values).items())):
                batch = payloads(sch, query, seed=i)
                t0 = time.monotonic()
                name = f"{key} (query)" if query else key
                f.sent[name] = send(bus, key, query, batch)
                f.took_s[name] = time.monotonic() - t0
                refused = sum(len(batch.get(k, [])) for k in REFUSED) if sch else 0
                for n in nodes:
                    f.expected[n] = f.expected.get(n, 0) + refused
            wait_until(counted, timeout_s=60, interval_s=0.5)
        report(f)
        yield f
    finally:
        if bus is not None:
            bus.close()
        stack.close()
        log.close()


def rejected(f: Fuzzed, node: str) -> int:
    return int(f.after.get(node, {}).get("rejected", 0)) - int(f.before[node].get("rejected", 0))


def report(f: Fuzzed) -> None:
    print("\nkey: sent per kind")
    for key, count in f.sent.items():
        print(
            f"  {key}: "
            + ", ".join(f"{k} {v}" for k, v in count.items())
            + f" ({f.took_s[key]:.1f} s)"
        )
    print("node: refused (expected at least), by reason; errors")
    for n in f.before:
        a, b = f.after.get(n, {}), f.before[n]
        reasons = {
            r: v - b.get("rejected_by_reason", {}).get(r, 0)
            for r, v in a.get("rejected_by_reason", {}).items()
        }
        errors = int(a.get("errors", 0)) - int(b.get("errors", 0))
        print(
            f"  {n}: {rejected(f, n)} ({f.expected.get(n, 0)}) {reasons}; errors {errors} "
            f"{a.get('errors_by_kind', '')}"
        )


def test_every_node_survives_the_fuzzing_and_counts_what_it_refused(fuzzed):
    f = fuzzed
    assert sum(sum(c.values()) for c in f.sent.values()) > 2000
    for name in f.stack.graph.nodes:
        c = f.stack.child(name)
        assert c.proc is not None and c.proc.poll() is None, f"{name} died"
        assert c.restarts == 0, f"{name} was restarted {c.restarts} times"
    health = {k.rsplit("/", 1)[-1] for k in f.bus.alive(f"kinbot/{f.bus.robot}/health/*", 3.0)}
    for name in f.before:
        assert name in health, f"{name} lost its health token"
        assert stats(f.bus, name) is not None, f"{name} no longer answers its stats"
    for name, want in f.expected.items():
        assert rejected(f, name) >= want, (name, f.after[name])
    for name in f.before:  # a message is refused with a reason, never met with an exception
        a, b = f.after.get(name, {}), f.before[name]
        assert a.get("errors", 0) == b.get("errors", 0), (name, a.get("errors_by_kind"))


class Latest:
    """The latest message of a key, and how many came, from a subscription."""

    def __init__(self, bus: Bus, key: str, schema: str) -> None:
        self.msg: dict[str, Any] | None = None
        self.count = 0
        self.all: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        bus.subscribe(key, schema, self._on)

    def _on(self, msg: dict[str, Any], _key: str) -> None:
        with self._lock:
            self.msg, self.count = msg, self.count + 1
            self.all.append(msg)

    def where(self, pred: Any) -> dict[str, Any] | None:
        with self._lock:
            return next((m for m in reversed(self.all) if pred(m)), None)


def test_after_the_fuzzing_a_normal_message_of_each_key_still_does_its_job(fuzzed):
    f, bus, robot = fuzzed, fuzzed.bus, fuzzed.bus.robot
    site = f.values["site"]
    truth = Latest(bus, f"kinbot/sim/{robot}/truth", "Truth")
    pose = Latest(bus, f"kinbot/{robot}/pose", "PoseEstimate")
    motor = Latest(bus, f"kinbot/{robot}/motor/state", "MotorState")
    flows = {
        k: Latest(bus, f"kinbot/{robot}/{k}", s)
        for k, s in [
            ("odom", "Odometry"),
            ("scan", "RangeScan"),
            ("depth", "DepthFrame"),
            ("obstacle", "ObstacleEvent"),
        ]
    }
    assert wait_until(lambda: truth.msg is not None, 20)

    # motor/cmd: a stop drops the fuzzed motions queued; then a command reaches the gateway
    # (its state names the command)
    cmd_id = 4_000_000_000
    bus.publish(f"kinbot/{robot}/motor/cmd", "MotionCommand", {"id": cmd_id - 1, "kind": "stop"})
    bus.publish(
        f"kinbot/{robot}/motor/cmd",
        "MotionCommand",
        {"id": cmd_id, "kind": "forward", "magnitude": 2},
    )
    assert wait_until(lambda: motor.where(lambda m: m["command_id"] == cmd_id), 20), motor.msg

    # sim control: a teleport puts the robot back at the start
    sx, sy, sth = f.to_map.apply(*START_WORLD)
    bus.publish(
        f"kinbot/sim/{robot}/control",
        "SimControl",
        {"op": "teleport", "x": sx, "y": sy, "theta": sth},
    )
    assert wait_until(
        lambda: (
            truth.msg is not None and math.hypot(truth.msg["x"] - sx, truth.msg["y"] - sy) < 0.05
        ),
        20,
    ), truth.msg

    # pose/global, then pose/hint: the localiser forgets, then takes the hint
    bus.publish(f"kinbot/{robot}/pose/global", "LocaliseGlobal", {"reason": "after fuzzing"})
    assert wait_until(lambda: pose.msg is not None and pose.msg["mode"] == "global", 20), pose.msg
    bus.publish(
        f"kinbot/{robot}/pose/hint",
        "PoseHint",
        {"x": sx, "y": sy, "theta": sth, "sigma_xy_m": 0.1, "sigma_theta_rad": 0.1},
    )

    def near_start() -> bool:
        m = pose.msg
        return (
            m is not None and m["mode"] != "global" and math.hypot(m["x"] - sx, m["y"] - sy) < 0.3
        )

    assert wait_until(near_start, 20), pose.msg

    # odometry, scans and depth still flow and keep the localiser and the obstacle watch producing
    counts = {k: v.count for k, v in flows.items()}
    n_pose = pose.count
    assert wait_until(lambda: all(v.count > counts[k] + 3 for k, v in flows.items()), 20), counts
    assert wait_until(lambda: pose.count > n_pose + 3, 20)

    # queryables: a patch reset, a map, a plan, and the latest states
    (r,) = bus.get(
        f"kinbot/site/{site}/map/patch",
        "PatchReply",
        {"op": "reset", "robot": robot, "reason": "after fuzzing"},
        "MapPatch",
        10.0,
    )
    assert r.msg is not None and r.msg["ok"], r
    (r,) = bus.get(f"kinbot/site/{site}/map", "Map", {"layers": ["occ"]}, "MapRequest", 10.0)
    assert r.msg is not None and r.msg["occ"].size > 0, r
    gx, gy, _ = f.to_map.apply(*GOAL_WORLD, 0.0)
    (r,) = bus.get(
        f"kinbot/site/{site}/plan",
        "Path",
        {"start": [sx, sy], "goal": [gx, gy]},
        "PlanRequest",
        10.0,
    )
    assert r.msg is not None and r.msg["status"] == "OK", r
    for key, sch in [
        ("motor/state", "MotorState"),
        ("pose", "PoseEstimate"),
        ("nav/state", "NavState"),
    ]:
        replies = bus.get(f"kinbot/{robot}/{key}", sch, timeout_s=5.0)
        assert any(x.msg is not None for x in replies), (key, replies)


def test_after_the_fuzzing_the_robot_drives_to_a_goal_and_the_recording_holds_it(fuzzed):
    f, bus, robot = fuzzed, fuzzed.bus, fuzzed.bus.robot
    nav = Latest(bus, f"kinbot/{robot}/nav/state", "NavState")
    path = Latest(bus, f"kinbot/{robot}/path", "Path")
    # the fuzzing's valid OperatorStops may have left the wheels held: a person releases them
    motor = Latest(bus, f"kinbot/{robot}/motor/state", "MotorState")
    t0 = time.time_ns()
    bus.publish(f"kinbot/{robot}/stop", "OperatorStop", {"hold": False, "by": "after-fuzz"})

    def released() -> dict[str, Any] | None:
        return motor.where(lambda m: m["stamp_ns"] > t0 and m.get("held_by", "") == "")

    assert wait_until(released, 30), motor.msg
    gx, gy, _ = f.to_map.apply(*GOAL_WORLD, 0.0)
    bus.publish(f"kinbot/{robot}/goal", "Goal", {"x": gx, "y": gy, "id": "after-fuzz"})
    assert wait_until(lambda: path.where(lambda m: m["goal_id"] == "after-fuzz"), 30), path.msg

    def done():
        return nav.where(
            lambda m: m["goal_id"] == "after-fuzz" and m["state"] in ("arrived", "failed")
        )

    assert wait_until(done, 90, 0.2), nav.msg
    assert done()["state"] == "arrived", done()
    f.stack.close()  # the recording is finalised
    goals, arrived = [], []
    for m in iter_recording(f.recording, keys=f"kinbot/{robot}/**"):
        try:  # the recording holds the fuzzed payloads too
            s = codec.decode(m.payload)
        except MessageError:
            continue
        if m.key.endswith("/goal") and isinstance(s.get("id"), str) and s["id"] == "after-fuzz":
            goals.append(s)
        elif m.key.endswith("/nav/state") and isinstance(s.get("goal_id"), str):
            arrived += [s] if s["goal_id"] == "after-fuzz" and s.get("state") == "arrived" else []
    assert goals, "the goal sent after the fuzzing is not in the recording"
    assert arrived, "the arrival is not in the recording"
