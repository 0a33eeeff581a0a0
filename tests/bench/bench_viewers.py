"""The viewers: the console page and the Foxglove bridge, each a real process on a loopback
router, fed by a publisher of real messages in this process.

Console latency: poses stamped with the wall clock (time.time_ns) at 30 Hz; the page, opened
in headless chromium with `?latency`, records for each pose the wall clock of the animation
frame that drew it (performance.timeOrigin + performance.now(), the same machine's clock).

CPU: the console's and the bridge's share of a core over a window of 30 Hz QVGA depth frames,
30 Hz poses, odometry and obstacle events, 4 Hz nav states and a path a second, first with no
viewer connected, then with the page open and a Foxglove client subscribed to every topic.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

import numpy as np
import psutil
from websockets.sync.client import connect

from common.bus import Bus
from common.waiting import wait_until
from evaluation.synthetic.depth_scene import box_frame
from tests.bench.report import record, section
from tests.support import PY, Proc, bus_args, free_port, open_bus

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
SITE = "lab"
RATE_HZ = 30.0
WINDOW_S = float(os.environ.get("KINBOT_BENCH_VIEWER_S", "20"))
UPDATE_RATE_HZ = 10.0  # the console's update_rate_hz (deploy/params.yaml): the page's period
# per-process figures measured on the running stack (issue 17's table), % of a core
PEERS = "depth capture 6.5 %, obstacle watch 9 % of a core"


def answer_map(bus: Bus) -> None:
    """The site map as the map store answers it: a 10 x 6 m room at 5 cm with walls."""
    occ = np.zeros((120, 200), dtype=np.int8)
    occ[[0, -1], :] = 100
    occ[:, [0, -1]] = 100

    def reply(_req: Any, _key: str, _params: Any) -> dict[str, Any]:
        return {
            "stamp_ns": time.time_ns(),
            "site": SITE,
            "version": 1,
            "resolution_m": 0.05,
            "origin": [0.0, 0.0],
            "width": 200,
            "height": 120,
            "occ": occ,
        }

    bus.queryable(f"kinbot/site/{SITE}/map", "Map", reply, "MapRequest")


def pose_at(a: float) -> dict[str, Any]:
    """The robot `a` rad round a 2 m circle in the room, heading along it."""
    return {
        "stamp_ns": time.time_ns(),
        "x": 5.0 + 2.0 * math.cos(a),
        "y": 3.0 + 2.0 * math.sin(a),
        "theta": a + math.pi / 2,
        "cov": [1e-3, 0, 0, 0, 1e-3, 0, 0, 0, 1e-3],
        "converged": True,
        "confidence": 0.9,
        "particles": 500,
        "mode": "tracking",
    }


class Feed:
    """Publishes on its own thread: first BACKLOG poses 5 cm apart at 1 kHz (a robot that has
    driven a while: both viewers' tracks full), then poses at RATE_HZ, 0.3 m/s; with `load`,
    also depth, odometry, obstacle events, nav states (every 8th tick) and a path (every 30th)."""

    BACKLOG = 5000

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.load = False
        self.driven = threading.Event()  # the backlog is out
        self._stop = threading.Event()
        self._frame = box_frame([], width=320)  # QVGA, the floor in view
        self._thread = threading.Thread(target=self._run, name="feed", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        pose = self.bus.publisher("kinbot/r1/pose", "PoseEstimate")
        depth = self.bus.publisher("kinbot/r1/depth", "DepthFrame")
        odom = self.bus.publisher("kinbot/r1/odom", "Odometry")
        obstacle = self.bus.publisher("kinbot/r1/obstacle", "ObstacleEvent")
        nav = self.bus.publisher("kinbot/r1/nav/state", "NavState")
        path = self.bus.publisher("kinbot/r1/path", "Path")
        for k in range(self.BACKLOG, 0, -1):
            pose.put(pose_at(-0.025 * k))
            self._stop.wait(0.001)
        self.driven.set()
        next_t = time.monotonic()
        for i in range(1 << 62):
            if self._stop.is_set():
                return
            a = 0.3 / RATE_HZ / 2.0 * i
            if self.load:
                now = time.time_ns()
                p = pose_at(a)
                depth.put({**self._frame, "stamp_ns": now, "seq": i})
                odom.put(
                    {
                        "stamp_ns": now,
                        "seq": i,
                        "x": p["x"],
                        "y": p["y"],
                        "theta": p["theta"],
                        "left_m": 0.0,
                        "right_m": 0.0,
                        "moving": True,
                    }
                )
                obstacle.put(
                    {
                        "stamp_ns": now,
                        "blocked": False,
                        "distance_m": 0.0,
                        "segment": 0,
                        "points": 0,
                        "state": "clear",
                    }
                )
                if i % 8 == 0:
                    nav.put(nav_state(now))
                if i % 30 == 0:
                    path.put(path_ahead(now, a))
            pose.put(pose_at(a))  # last, stamped now: the console's latency starts here
            next_t += 1 / RATE_HZ
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


def nav_state(now: int) -> dict[str, Any]:
    return {
        "stamp_ns": now,
        "state": "driving",
        "goal": [7.0, 3.0],
        "goal_id": "bench",
        "segment": 1,
        "segments": 3,
        "progress": 0.4,
        "reason": "",
    }


def path_ahead(now: int, a: float) -> dict[str, Any]:
    """A path of 20 waypoints along the circle ahead of the robot."""
    pts = [
        [5.0 + 2.0 * math.cos(a + k * 0.1), 3.0 + 2.0 * math.sin(a + k * 0.1)] for k in range(20)
    ]
    return {
        "stamp_ns": now,
        "goal_id": "bench",
        "status": "OK",
        "message": "",
        "waypoints": pts,
        "raw_length_m": 4.0,
        "length_m": 3.8,
        "map_version": 1,
        "time_ms": 5.0,
    }


class FoxgloveClient:
    """A Foxglove WebSocket client on its own thread, subscribed to every channel the bridge
    advertises; counts the messages it receives per topic."""

    def __init__(self, url: str) -> None:
        self.got: dict[str, int] = {}
        self._stop = threading.Event()
        self._url = url
        self._thread = threading.Thread(target=self._run, name="foxglove", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        topics: dict[int, str] = {}  # subscription id (= channel id) -> topic
        protocols: Any = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
        # the server leaves the closing handshake unanswered: do not wait long for it
        with connect(self._url, subprotocols=protocols, close_timeout=0.5) as ws:
            while not self._stop.is_set():
                with suppress(TimeoutError):
                    self._take(ws, ws.recv(timeout=0.2), topics)

    def _take(self, ws: Any, frame: str | bytes, topics: dict[int, str]) -> None:
        """Subscribe to what is advertised; count message data (subscription id u32, log time
        u64, payload)."""
        if isinstance(frame, bytes):
            if frame[0] == 0x01:
                topic = topics.get(int.from_bytes(frame[1:5], "little"), "?")
                self.got[topic] = self.got.get(topic, 0) + 1
            return
        msg = json.loads(frame)
        if msg["op"] == "advertise":
            topics.update({c["id"]: c["topic"] for c in msg["channels"]})
            subs = [{"id": c["id"], "channelId": c["id"]} for c in msg["channels"]]
            ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


@contextmanager
def page(url: str) -> Iterator[Any]:
    """The console page in headless chromium (Playwright), shown once it has the map and a pose."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True)
        try:
            pg = browser.new_page(viewport={"width": 1400, "height": 800})
            pg.goto(url)
            wait_until(
                lambda: pg.evaluate("window.kinbot.mapFrame !== null && window.kinbot.poses > 0"),
                60,
            )
            yield pg
        finally:
            browser.close()


def drawn(pg: Any, seconds: float) -> np.ndarray:
    """[stamp, arrived, drawn] wall clock ms of every pose the page drew over the next
    `seconds` (see console.js)."""
    pg.evaluate("window.kinbot.latency.length = 0")
    time.sleep(seconds)
    return np.array(pg.evaluate("window.kinbot.latency"), dtype=np.float64).reshape(-1, 3)


def latency_figures(rows: np.ndarray, what: str, seconds: float) -> None:
    period_ms = 1000 / UPDATE_RATE_HZ
    lat = rows[:, 2] - rows[:, 0]
    for q in (50, 95, 99):
        record(
            f"console: pose published -> drawn p{q}{what}",
            float(np.percentile(lat, q)),
            "ms",
            f"page update period {period_ms:.0f} ms (update_rate_hz {UPDATE_RATE_HZ:g})",
        )
    record(
        f"console: of which message -> drawn p95{what}",
        float(np.percentile(rows[:, 2] - rows[:, 1], 95)),
        "ms",
        f"one frame at 60 Hz: {1000 / 60:.0f} ms",
    )
    span_s = (rows[-1, 2] - rows[0, 2]) / 1000 if len(rows) > 1 else seconds
    record(
        f"console: page updates{what}",
        (len(rows) - 1) / span_s,
        "Hz",
        f">= {UPDATE_RATE_HZ:g} Hz asked; poses published at {RATE_HZ:g} Hz",
    )


def start(tmp: Path) -> tuple[list[Proc], str, int, int]:
    """A router, the console and the bridge, each ready; their endpoint and ports."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = Proc([PY, "-m", "common.router", "--listen", ep], tmp / "router.log")
    router.wait_for("router listening")
    console_port, bridge_port = free_port(), free_port()
    console = Proc(
        [PY, "-m", "services.console", *bus_args(ep), "--set", f"port={console_port}"],
        tmp / "console.log",
    )
    bridge = Proc(
        [
            PY,
            "-m",
            "services.foxglove_bridge",
            "serve",
            *bus_args(ep),
            "--set",
            f"port={bridge_port}",
        ],
        tmp / "bridge.log",
    )
    console.wait_for("console on")
    bridge.wait_for("foxglove server on")
    return [router, console, bridge], ep, console_port, bridge_port


def run(tmp: Path) -> bool:
    procs, ep, console_port, bridge_port = start(tmp)
    viewers = {"console": procs[1], "bridge": procs[2]}
    bus = open_bus(ep)
    feed: Feed | None = None
    ok = True
    try:
        answer_map(bus)
        feed = Feed(bus)
        taken(bus, feed)
        url = f"http://127.0.0.1:{console_port}/?latency"
        if CHROMIUM is None:
            print("  no chromium (deploy/run_tests.sh installs Debian's): no page figures")
        else:
            section(f"console latency: {RATE_HZ:g} Hz poses, nothing else, over {WINDOW_S:g} s")
            with page(url) as pg:
                latency_figures(drawn(pg, WINDOW_S), "", WINDOW_S)
            machine_load()
        feed.load = True
        load = f"{RATE_HZ:g} Hz QVGA depth, poses, odometry"
        section(f"CPU with {load}, no viewer connected, over {WINDOW_S:g} s")
        cpu_figures(measure_while(lambda: time.sleep(WINDOW_S), viewers), "no viewer")
        section(f"CPU with {load}, the page open and a Foxglove client on every topic")
        client = FoxgloveClient(f"ws://127.0.0.1:{bridge_port}")
        try:
            if CHROMIUM is None:
                cpu_figures(measure_while(lambda: time.sleep(WINDOW_S), viewers), "Foxglove client")
            else:
                with page(url) as pg:
                    rows: list[np.ndarray] = []
                    shares = measure_while(lambda: rows.append(drawn(pg, WINDOW_S)), viewers)
                    cpu_figures(shares, "page + Foxglove client")
                    latency_figures(rows[0], " (under load)", WINDOW_S)
        finally:
            client.close()
        got = client.got
        print(f"  Foxglove client received: {dict(sorted(got.items()))}")
        for topic in ("/robot", "/depth", "/map"):
            if not got.get(topic):
                print(f"  Foxglove client got nothing on {topic}")
                ok = False
    finally:
        if feed is not None:
            feed.close()
        bus.close()
        for p in reversed(procs):
            p.stop()
    return ok


def taken(bus: Bus, feed: Feed) -> None:
    """Return once the console and the bridge have each taken the feed's backlog of poses (by
    their stats replies)."""

    def counts() -> dict[str, int]:
        out = {}
        for r in bus.get("kinbot/r1/*/stats", "Stats", None, None, 1.0):
            if r.msg is not None:
                extra = r.msg.get("extra", {})
                out[str(r.msg["service"])] = int(extra.get("poses", extra.get("received", 0)))
        return out

    assert feed.driven.wait(60), "the backlog of poses was never sent"
    ok = wait_until(
        lambda: min(counts().get(n, 0) for n in ("console", "foxglove_bridge")) >= feed.BACKLOG,
        60,
        interval_s=0.5,
    )
    assert ok, f"the viewers took only {counts()} of {feed.BACKLOG} poses"


def measure_while(work: Callable[[], None], procs: dict[str, Proc]) -> dict[str, float]:
    """CPU shares of `procs` over the time `work` takes."""
    ps = {n: psutil.Process(p.p.pid) for n, p in procs.items()}
    t0 = {n: sum(p.cpu_times()[:2]) for n, p in ps.items()}
    w0 = time.monotonic()
    work()
    wall = time.monotonic() - w0
    return {n: 100 * (sum(p.cpu_times()[:2]) - t0[n]) / wall for n, p in ps.items()}


def cpu_figures(shares: dict[str, float], what: str) -> None:
    for name, share in shares.items():
        record(f"{name}: CPU share, {what}", share, "% core", PEERS)
    machine_load()


def machine_load() -> None:
    """Other work on the machine shows in the latencies: say how much there was."""
    one, five, _ = os.getloadavg()
    print(f"  (load average {one:.1f} over 1 min, {five:.1f} over 5 min, {os.cpu_count()} cores)")


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="kinbot-bench-viewers-") as d:
        ok = run(Path(d))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
