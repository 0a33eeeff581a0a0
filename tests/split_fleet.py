"""A split fleet as people start it: one `services.launch --profile split-robot --robot rN` per
robot laptop (its own router, simulator and certificates), one `--profile split-offboard
--robots r1,r2,...` whose router links to every robot router.

    fleet = SplitFleet(out, site_map, ["fa", "fb"])                  # all on this loopback
    fleet = SplitFleet(out, site_map, robots, place=Namespaces(link))  # a namespace each
    try:
        fleet.start(); fleet.wait_ready()
        ...
    finally:
        fleet.stop()

The secrets are the run's own (`secrets init --robots`, `<out>/secrets`). Each launcher records
(or not: `only`) into `<out>/<role>/`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from services.launch import certs
from tests.netns import Link
from tests.support import PY, Proc, free_port

OFFBOARD = "offboard"


class Loopback:
    """Every machine on this loopback: free ports for each router's listeners."""

    def address(self, _role: str) -> str:
        return "127.0.0.1"

    def local(self, _role: str) -> str:
        return f"tls/127.0.0.1:{free_port()}"

    def link_port(self) -> int:
        return free_port()

    def exec(self, _role: str, argv: list[str]) -> list[str]:
        return argv


@dataclass
class Namespaces:
    """A network namespace per machine (tests/netns.py): robot i is role `robot<i>`."""

    link: Link

    def address(self, role: str) -> str:
        return self.link.addresses[role]

    def local(self, _role: str) -> str:
        return "tls/127.0.0.1:7447"

    def link_port(self) -> int:
        return 7448

    def exec(self, role: str, argv: list[str]) -> list[str]:
        return self.link.exec(role, argv)


@dataclass
class SplitFleet:
    out: Path
    map_dir: Path
    robots: list[str]
    place: Loopback | Namespaces = field(default_factory=Loopback)
    world: str = "worlds/default.yaml"
    sets: tuple[str, ...] = ("sim.depth_rate_hz=10",)  # the robot laptops' launchers
    robot_sets: dict[str, tuple[str, ...]] = field(default_factory=dict)  # one robot's more
    only_robot: tuple[str, ...] = ()  # the nodes each launcher starts (all when empty)
    only_offboard: tuple[str, ...] = ()
    procs: dict[str, Proc] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.roles = {r: f"robot{i + 1}" for i, r in enumerate(self.robots)}
        self.local = {role: self.place.local(role) for role in [*self.roles.values(), OFFBOARD]}
        port = self.place.link_port
        self.links = {
            r: f"tls/{self.place.address(role)}:{port()}" for r, role in self.roles.items()
        }
        self.secrets = self.out / "secrets"
        addresses = [f"{r}={self.place.address(role)}" for r, role in self.roles.items()]
        certs.init(self.secrets, robot_addresses=addresses, robots=self.robots)

    def _launch(self, role: str, profile: str, args: list[str], only: tuple[str, ...]) -> Proc:
        runs = self.out / role
        runs.mkdir(parents=True, exist_ok=True)
        argv = [PY, "-m", "services.launch", "--profile", profile, "--world", self.world]
        argv += ["--map", str(self.map_dir), "--runs", str(runs), "--secrets", str(self.secrets)]
        argv += ["--router", self.local[role], *args]
        if only:
            argv += ["--only", *only]
        return Proc(self.place.exec(role, argv), self.out / f"{role}.log")

    def start(self) -> None:
        for r, role in self.roles.items():
            args = ["--robot", r, "--link", self.links[r]]  # its link listener
            sets = [*self.sets, *self.robot_sets.get(r, ())]
            args += [a for s in sets for a in ("--set", s)]
            self.procs[role] = self._launch(role, "split-robot", args, self.only_robot)
        links = ",".join(f"{r}={e}" for r, e in self.links.items())
        args = ["--robots", ",".join(self.robots), "--link", links]
        args += ["--console-port", str(free_port())]
        self.procs[OFFBOARD] = self._launch(OFFBOARD, "split-offboard", args, self.only_offboard)

    def wait_ready(self, timeout_s: float = 300.0) -> None:
        for p in self.procs.values():
            p.wait_for("every node ready after", timeout_s)

    def log(self) -> str:
        return "\n".join(f"--- {r}\n{p.output()[-6000:]}" for r, p in self.procs.items())

    def stop(self, timeout_s: float = 40.0) -> None:
        """Every launcher, the offboard one first (its navigators stop driving the robots)."""
        for role in [OFFBOARD, *self.roles.values()]:
            if role in self.procs:
                self.procs[role].stop(timeout_s=timeout_s)
