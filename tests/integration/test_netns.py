"""The split deployment on a network: robot and offboard PC in network namespaces of their own,
joined by one bridged link (tests/netns.py), each running its launch profile unchanged, over
mutual TLS with secrets each test issues for itself; an attacker in a third namespace.

Skipped where the machine cannot create namespaces (not root, no `ip`)."""

from __future__ import annotations

import itertools
import re
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml

from common import codec
from common.bus import DEPLOY_ZENOH
from common.paths import ROOT
from common.recording import iter_recording
from evaluation.demo.faults import fault_effects
from evaluation.demo.score import load, score
from services.launch import certs
from services.launch.zconfig import client_path, write_configs
from tests import toxiproxy
from tests.attacker import Listener, attack
from tests.netns import ADDRESSES, Link, unavailable
from tests.split_mission import LOCAL, ROBOT_PORT, SplitMission, make_secrets
from tests.support import PY, Proc

CUT_S = 3.0  # the link is down this long, mid-drive
LATENCY_MS = 50  # added each way by the proxy
POSE_TIMEOUT_S = yaml.safe_load((ROOT / "deploy" / "params.yaml").read_text())["navigator"][
    "pose_timeout_s"
]
# exit 0 if a TCP connection to argv[1]:argv[2] opens, 1 if it is refused or times out
PROBE = (
    "import socket, sys\n"
    "try:\n"
    "    socket.create_connection((sys.argv[1], int(sys.argv[2])), timeout=5).close()\n"
    "except OSError:\n"
    "    sys.exit(1)\n"
)


@pytest.fixture
def link() -> Iterator[Link]:
    reason = unavailable()
    if reason is not None:
        pytest.skip(reason)
    with Link() as lk:
        yield lk


def seqs(mcap: Path, key: str) -> list[tuple[float, int]]:
    """(log time s, seq) of every message on `key`."""
    out = []
    for m in iter_recording(mcap):
        if m.key == key:
            msg: dict[str, Any] = codec.decode(m.payload)
            out.append((m.log_time_ns / 1e9, int(msg["seq"])))
    return out


def delays(mcap: Path, key: str) -> list[float]:
    """Seconds from each message's own stamp (its publisher's clock: the same machine here) to
    its log time in the recording."""
    out = []
    for m in iter_recording(mcap):
        if m.key == key:
            msg: dict[str, Any] = codec.decode(m.payload)
            out.append(m.log_time_ns / 1e9 - int(msg["stamp_ns"]) / 1e9)
    return out


def lossy_proxy(link: Link, log: Path) -> toxiproxy.Toxiproxy:
    """toxiproxy in the offboard namespace on 127.0.0.1:7448, forwarding to the robot router:
    50 ms added each way, and 2 % of its connections reset by the peer (toxiproxy's toxicity is
    the share of connections a toxic applies to)."""
    proxy = toxiproxy.Toxiproxy(link, "offboard", log)
    proxy.wait_ready()
    proxy.add("robot", listen=f"127.0.0.1:{ROBOT_PORT}", upstream=f"{ADDRESSES['robot']}:7448")
    proxy.toxic("robot", "latency", "upstream", latency=LATENCY_MS)
    proxy.toxic("robot", "latency", "downstream", latency=LATENCY_MS)
    proxy.toxic("robot", "reset_peer", "upstream", toxicity=0.02, timeout=0)
    names = {t["name"] for t in proxy.toxics("robot")}
    assert names == {"latency_upstream", "latency_downstream", "reset_peer_upstream"}, names
    return proxy


@pytest.mark.slow
@pytest.mark.alone
def test_a_mission_across_namespaces_arrives_through_latency_resets_and_a_3_s_link_cut(
    link, site_map, tmp_path
):
    """One mission for the three faults of a real network, to keep the suite short: the offboard
    router reaches the robot only through the proxy, and the link is cut for 3 s mid-drive."""
    reason = toxiproxy.unavailable()
    if reason is not None:
        pytest.skip(reason)
    proxy = lossy_proxy(link, tmp_path / "toxiproxy.log")
    m = SplitMission(
        link, site_map, tmp_path, "worlds/default.yaml", goal=(9.0, 0.8), robot_address="127.0.0.1"
    )
    cut: dict[str, float] = {}

    def cut_link(_client: Any) -> None:
        time.sleep(2.0)  # picks a moment well into the first drive; it bounds nothing
        cut["down"] = time.time()
        link.set_up("robot", False)
        time.sleep(CUT_S)
        link.set_up("robot", True)
        cut["up"] = time.time()
        # and one certain reset of the routers' connection (the 2 % toxic may never pick the one
        # long-lived connection): the proxy closes it, the offboard router connects again
        time.sleep(5.0)
        cut["reset"] = time.time()
        proxy.enable("robot", False)
        time.sleep(0.2)
        proxy.enable("robot", True)

    try:
        m.start()
        m.wait_ready()
        client = m.drive(cut_link)
    finally:
        m.stop()
        proxy.stop()
    assert client.p.returncode == 0, m.log()
    # scored as the demo scores, from the offboard PC's recording
    sc = score(load(m.recording("offboard"), m.robot))
    assert sc.ok(), (sc, m.log())
    # every odometry message crossed the proxy: it reached the offboard PC's recorder 50 ms or
    # more after the motor gateway stamped it
    d = delays(m.recording("offboard"), f"kinbot/{m.robot}/odom")
    assert len(d) > 100, len(d)
    assert min(d) >= LATENCY_MS / 1000, min(d)
    # after the reset the link came back: odometry reached the offboard PC again
    odom = seqs(m.recording("offboard"), f"kinbot/{m.robot}/odom")
    assert "reset" in cut and any(t > cut["reset"] + 1.0 for t, _ in odom), cut
    # the robot's own recording: it stopped on its own, stood, and drove on after the cut
    robot_mcap = m.recording("robot")
    assert m.goal_sent_at is not None
    effect = fault_effects(load(robot_mcap, m.robot), [("link", cut["down"])], m.goal_sent_at)[0]
    print(effect.line())
    assert effect.moving, effect
    # at rest within the navigator's limit for driving without a pose, as if its pause could
    # still reach the robot (the robot router closes the silent link after its 1 s lease and
    # the motor gateway stops the motion of a navigator it no longer sees)
    assert effect.rest_after_s is not None and effect.rest_after_s <= POSE_TIMEOUT_S, effect
    assert effect.rest_after_s < CUT_S, effect  # stood before the link came back
    assert effect.drove_on, effect
    # nothing of the robot's own streams is missing across the cut: every odometry message and
    # scan, and depth at the recorder's 10 Hz (every third frame of 30 Hz, give or take one)
    for key in (f"kinbot/{m.robot}/odom", f"kinbot/{m.robot}/depth", f"kinbot/{m.robot}/scan"):
        around = [s for t, s in seqs(robot_mcap, key) if cut["down"] - 1 <= t <= cut["up"] + 1]
        assert len(around) > 10, (key, around)
        steps = {b - a for a, b in itertools.pairwise(around)}
        assert steps <= ({2, 3, 4} if key.endswith("/depth") else {1}), (key, around)


# ---------------------------------------------------------------- an attacker on the link

ROBOT_LAN = f"tls/{ADDRESSES['robot']}:{ROBOT_PORT}"
SITE = "lab"  # the routers' default site
GOAL, CMD = "kinbot/r1/goal", "kinbot/r1/motor/cmd"
FORBIDDEN = [
    "kinbot/r1/depth",
    "kinbot/r1/scan",
    "kinbot/r1/odom",
    "kinbot/r1/pose",
    CMD,
]
MAP, PATCH = f"kinbot/site/{SITE}/map", f"kinbot/site/{SITE}/map/patch"
# a plain TLS client that trusts the CA and shows no certificate of its own
NO_CERT = [
    "transport/link/tls/enable_mtls:false",
    "transport/link/tls/connect_certificate:null",
    "transport/link/tls/connect_private_key:null",
]


@dataclass
class Routers:
    secrets: Path
    robot: Proc  # in the robot namespace: 127.0.0.1:7447 and the link listener
    offboard: Proc  # in the offboard namespace: 127.0.0.1:7447, linked to the robot's

    def listeners(self) -> list[Listener]:
        """The robot's recorder (it subscribes to everything) and the map store (it answers map
        queries), each on its own machine's router."""
        return [
            Listener("robot", client_path(self.secrets, "recorder"), LOCAL, [GOAL, *FORBIDDEN]),
            Listener("offboard", client_path(self.secrets, "map_store"), LOCAL, [], [MAP, PATCH]),
        ]


@pytest.fixture
def routers(link: Link, tmp_path: Path) -> Iterator[Routers]:
    """Both split routers (services.launch.router) with secrets of their own, linked."""
    secrets = make_secrets(tmp_path / "secrets")
    write_configs(secrets)
    router = [PY, "-m", "services.launch.router"]
    robot_argv = [*router, "robot", "--secrets", str(secrets), "--listen", LOCAL]
    robot = Proc(link.exec("robot", [*robot_argv, "--listen", ROBOT_LAN]), tmp_path / "robot.log")
    offboard = None
    try:
        robot.wait_for("router listening", 30)
        off_argv = [*router, "offboard", "--secrets", str(secrets), "--listen", LOCAL]
        off_argv += ["--connect", ROBOT_LAN]
        offboard = Proc(link.exec("offboard", off_argv), tmp_path / "offboard.log")
        offboard.wait_for("router listening", 30)
        yield Routers(secrets, robot, offboard)
    finally:
        if offboard is not None:
            offboard.stop()
        robot.stop()


def probe(link: Link, host: str, port: int) -> int:
    """0 if a TCP connection from the attacker to host:port opens, 1 if not."""
    argv = link.exec("attacker", [PY, "-c", PROBE, host, str(port)])
    return subprocess.run(argv, capture_output=True).returncode


@pytest.mark.slow
def test_an_attacker_without_a_certificate_of_the_ca_cannot_connect(link, routers, tmp_path):
    rogue = tmp_path / "rogue"  # a well-formed CA and operator certificate, of another CA
    certs.init(rogue, robot_addresses=[ADDRESSES["robot"]])
    write_configs(rogue)
    operator = client_path(routers.secrets, "operator")
    # the rogue client trusts the deployment's CA: only the robot router's check can refuse it
    trusting = [f"transport/link/tls/root_ca_certificate:{certs.Files(routers.secrets).ca_cert}"]
    # each with what the robot router's TLS listener logs when it refuses the handshake
    attempts = {
        "no certificate": (operator, ROBOT_LAN, NO_CERT, "peer sent no certificates"),
        "another CA": (client_path(rogue, "operator"), ROBOT_LAN, trusting, "BadSignature"),
        "plain tcp": (
            DEPLOY_ZENOH / "client.json5",
            ROBOT_LAN.replace("tls/", "tcp/"),
            [],
            "corrupt message",
        ),
    }
    for n, (what, (config, endpoint, cfg, why)) in enumerate(attempts.items()):
        out = tmp_path / f"attempt{n}"
        out.mkdir()
        heard = attack(link, out, endpoint, config, routers.listeners(), [GOAL], cfg=cfg)
        assert heard is None, f"{what}: a session opened: {heard}"
        assert why in routers.robot.output(), (what, routers.robot.output()[-3000:])
    # the robot router's link port is open to anyone on the link (the handshake refuses them);
    # the offboard PC's router is not on the link at all (it listens on its loopback only)
    assert probe(link, ADDRESSES["robot"], ROBOT_PORT) == 0
    assert probe(link, ADDRESSES["offboard"], 7447) == 1


@pytest.mark.slow
def test_the_operators_certificate_sets_goals_but_publishes_no_robot_data(link, routers, tmp_path):
    heard = attack(
        link,
        tmp_path,
        ROBOT_LAN,
        client_path(routers.secrets, "operator"),
        routers.listeners(),
        keys=[GOAL, *FORBIDDEN],
        queries=[MAP, PATCH],
        control=[GOAL, MAP],
    )
    assert heard is not None, "the operator's certificate was refused"
    assert heard[GOAL] >= 5 and heard[MAP] >= 5, heard
    assert all(heard[k] == 0 for k in [*FORBIDDEN, PATCH]), heard
    # the robot router refused each of them, and its log says who tried what
    log = routers.robot.output()
    for key in [*FORBIDDEN, PATCH]:
        line = re.compile(
            rf"access control refused \S+ \(ingress\) on {re.escape(key)} for operator "
        )
        assert line.search(log), (key, log[-3000:])
    refused = [ln for ln in log.splitlines() if "access control refused" in ln]
    assert not any(f" on {GOAL} " in ln or f" on {MAP} " in ln for ln in refused), refused
