"""The offboard link: one-way latency between two routers on loopback, plain TCP against the
split deployment's mutual TLS (with and without its generated ACL), for a 640x480 depth frame
(614 KB) from the robot side and a small pose message from the offboard side. The sender and
receiver are on different routers, so every message crosses the link."""

from __future__ import annotations

import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from common.bus import DEPLOY_ZENOH, Bus, open_bus
from services.launch import certs
from services.launch.zconfig import client_path, write_configs
from tests.bench.bench_bus import depth_frame, latency_between
from tests.bench.report import record, section
from tests.support import PY, Proc, free_port

FRAMES, FRAME_PERIOD_S = 60, 1 / 15  # a round (the first 10 of each are dropped)
POSES, POSE_PERIOD_S = 150, 1 / 50
# the configurations take turns, so that the load of a shared machine falls on each alike
ROUNDS = 3
MODES = ("tcp", "tls", "tls+acl")


def pose(i: int) -> dict[str, Any]:
    return {
        "stamp_ns": time.time_ns(),
        "x": 1.0 + i * 1e-3,
        "y": 2.0,
        "theta": 0.5,
        "cov": [0.0] * 9,
        "converged": True,
        "confidence": 0.9,
        "particles": 500,
        "mode": "tracking",
    }


def routed(tx: Bus, rx: Bus, key: str, schema: str, make: Any) -> None:
    """Put on `key` until a subscriber of rx sees it: the test probe keys of tests.support are
    not in the ACL, so the route is proven on the measured key itself."""
    seen = threading.Event()
    rx.subscribe(key, schema, lambda _m, _k: seen.set())
    while not seen.is_set():
        tx.publish(key, schema, make(0))
        seen.wait(0.1)


class Link:
    """Two routers linked on loopback; `bus(side, user)` opens a client of one of them."""

    def __init__(self, tmp: Path, mode: str) -> None:
        self.mode, self.tmp = mode, tmp
        proto = "tcp" if mode == "tcp" else "tls"
        self.local = {s: f"{proto}/127.0.0.1:{free_port()}" for s in certs.ROUTERS}
        lan = f"{proto}/127.0.0.1:{free_port()}"
        if mode == "tcp":
            base = [PY, "-m", "common.router"]
            cmds = {s: [*base] for s in certs.ROUTERS}
        else:
            write_configs(tmp)
            base = [PY, "-m", "services.launch.router"]
            cmds = {s: [*base, s, "--secrets", str(tmp)] for s in certs.ROUTERS}
            if mode == "tls":  # the transport alone, without the access control
                for s in certs.ROUTERS:
                    cmds[s] += ["--cfg", "access_control/enabled:false"]
        cmds["robot"] += ["--listen", self.local["robot"], "--listen", lan]
        cmds["offboard"] += ["--listen", self.local["offboard"], "--connect", lan]
        self.procs = []
        for s in certs.ROUTERS:
            self.procs.append(Proc(cmds[s], tmp / f"{mode}-{s}.log"))
            self.procs[-1].wait_for("router listening")

    def bus(self, side: str, user: str) -> Bus:
        if self.mode == "tcp":
            return open_bus(self.local[side], config=DEPLOY_ZENOH / "client.json5")
        return open_bus(self.local[side], config=client_path(self.tmp, user))

    def close(self) -> None:
        for p in reversed(self.procs):
            p.stop()


# what is measured: (name, sender side and user, receiver side and user, key, schema, message,
# count, period s)
STREAMS = [
    (
        "depth",
        ("robot", "depth_capture"),
        ("offboard", "operator"),
        "kinbot/r1/depth",
        "DepthFrame",
        depth_frame,
        FRAMES,
        FRAME_PERIOD_S,
    ),
    (
        "pose",
        ("offboard", "localiser"),
        ("robot", "obstacle_watch"),
        "kinbot/r1/pose",
        "PoseEstimate",
        pose,
        POSES,
        POSE_PERIOD_S,
    ),
]


def measure(tmp: Path, mode: str) -> dict[str, np.ndarray]:
    link = Link(tmp, mode)
    out = {}
    try:
        for name, tx, rx, key, schema, make, n, period in STREAMS:
            out[name] = latency_between(
                link.bus(*tx),
                link.bus(*rx),
                key,
                schema,
                make,
                n,
                period,
                lambda a, b, key=key, schema=schema, make=make: routed(a, b, key, schema, make),
            )
    finally:
        link.close()
    return out


def main() -> None:
    section("offboard link: two routers on loopback, one-way latency")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        certs.init(tmp, robot_addresses=["127.0.0.1"])
        got: dict[str, dict[str, list[np.ndarray]]] = {m: {} for m in MODES}
        for _ in range(ROUNDS):
            for mode in MODES:
                for name, lat in measure(tmp, mode).items():
                    got[mode].setdefault(name, []).append(lat)
    pooled = {m: {n: np.concatenate(v) for n, v in got[m].items()} for m in MODES}
    names = {"depth": "depth frame 640x480 (614 KB)", "pose": "pose"}
    for what, label in names.items():
        plain = pooled["tcp"][what]
        for mode in MODES[1:]:
            lat = pooled[mode][what]
            for stat, q in (("median", 50), ("p99", 99)):
                record(
                    f"link {mode}: {label} {stat}",
                    float(np.percentile(lat, q)),
                    "ms",
                    f"plain tcp {np.percentile(plain, q):.3g} ms (same run, n={len(plain)})",
                )


if __name__ == "__main__":
    main()
