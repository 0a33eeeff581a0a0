"""A whole mission of the split deployment across network namespaces (tests/netns.py).

    with Link() as link:
        m = SplitMission(link, site_map, tmp_path, world="worlds/default.yaml", goal=(9.0, 0.8))
        try:
            m.start(); m.wait_ready()
            m.drive(while_driving=lambda: ...)   # the goal, as the operator, from the offboard PC
        finally:
            m.stop()                             # both launchers, recordings finalised
        score(load(m.recording("offboard")))

`python -m services.launch --profile split-robot` runs in the robot namespace and
`--profile split-offboard` in the offboard one, over mutual TLS with a secrets folder of the
run's own (`<out>/secrets`: a CA whose robot certificate names 10.77.0.1, and 127.0.0.1 as
always): the robot router's link listener is `tls/10.77.0.1:7448`, and the offboard router dials
`tls/<robot_address>:7448` (the robot, or a proxy on the offboard loopback). Each launcher
records to its own runs folder. The robot is named after the link's tag (`robot`), so two runs on one machine never share
keys on a router they both reach.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from services.launch import certs
from services.launch.zconfig import client_path
from services.sim.frames import Rigid2D
from tests.netns import ADDRESSES, Link
from tests.support import PY, Proc

ROBOT_PORT = 7448  # the robot router's link listener (robot.json5)
LOCAL = "tls/127.0.0.1:7447"  # each machine's own router, for its services


def make_secrets(root: Path) -> Path:
    """A CA and every certificate, the robot router's naming its address on the link."""
    certs.init(root, robot_addresses=[ADDRESSES["robot"]])
    return root


class SplitMission:
    def __init__(
        self,
        link: Link,
        map_dir: Path,
        out: Path,
        world: str,
        goal: tuple[float, float],
        robot_address: str = ADDRESSES["robot"],
    ) -> None:
        self.link, self.map_dir, self.out, self.world = link, map_dir, out, world
        self.goal_world = goal
        self.robot_address = robot_address
        self.robot = f"r{link.tag}"
        self.secrets = make_secrets(out / "secrets")
        self.procs: dict[str, Proc] = {}
        self.goal_sent_at: float | None = None  # wall time (s), the recordings' clock

    def _launch(self, role: str) -> Proc:
        runs = self.out / role
        runs.mkdir(parents=True, exist_ok=True)
        argv = [
            PY,
            "-m",
            "services.launch",
            "--profile",
            f"split-{role}",
            "--world",
            self.world,
            "--map",
            str(self.map_dir),
            "--runs",
            str(runs),
            "--robot",
            self.robot,
            "--secrets",
            str(self.secrets),
            "--router",
            LOCAL,
            "--link",
            f"tls/{self.robot_address if role == 'offboard' else ADDRESSES['robot']}:{ROBOT_PORT}",
        ]
        return Proc(self.link.exec(role, argv), self.out / f"{role}.log")

    def start(self) -> None:
        self.procs["robot"] = self._launch("robot")
        self.procs["offboard"] = self._launch("offboard")

    def wait_ready(self, timeout_s: float = 300.0) -> None:
        """Both launchers saw every node of their profile ready (readiness, not a time bound)."""
        for role in ("robot", "offboard"):
            self.procs[role].wait_for("every node ready", timeout_s)

    def goal_map(self) -> tuple[float, float]:
        x, y, _ = Rigid2D.world_to_map(self.map_dir).apply(*self.goal_world)
        return x, y

    def drive(
        self, while_driving: Callable[[Proc], None] | None = None, timeout_s: float = 300.0
    ) -> Proc:
        """Send the goal as the operator from the offboard namespace and wait for its end;
        `while_driving(client)` runs once the navigator first says it drives."""
        gx, gy = self.goal_map()
        operator = str(client_path(self.secrets, "operator"))
        argv = [PY, "-m", "tests.netns_client", "goal", "--config", operator, "--connect", LOCAL]
        argv += ["--robot", self.robot]
        argv += ["--x", f"{gx}", "--y", f"{gy}"]
        client = Proc(self.link.exec("offboard", argv), self.out / "goal.log")
        self.procs["goal"] = client
        client.wait_for("sent", 60)
        self.goal_sent_at = time.time()
        if while_driving is not None:
            client.wait_for("nav: driving", timeout_s)
            while_driving(client)
        client.p.wait(timeout_s)
        return client

    def recording(self, role: str) -> Path:
        found = sorted((self.out / role).glob("*.mcap"))
        assert len(found) == 1, (role, found, self.log())
        return found[0]

    def log(self) -> str:
        return "\n".join(f"--- {r}\n{p.output()[-6000:]}" for r, p in self.procs.items())

    def stop(self) -> None:
        """Every process, the offboard side first (its recorder holds the score)."""
        for role in ("goal", "offboard", "robot"):
            if role in self.procs:
                self.procs[role].stop(timeout_s=40.0)
