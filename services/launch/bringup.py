"""Bring a profile of the process graph up: children in dependency order, readiness from the bus.

    stack = Stack(load_profile("all-in-one"), values, out=sys.stdout)
    stack.start()                      # returns at once; the supervisor runs in a thread
    stack.wait_ready(deadline_s=180)   # raises NotReady naming each node and what it waits for
    ...
    stack.close()                      # every node stopped in reverse order, recording finalised

A node is ready when its port accepts connections (`ready: listening`, the router) or when it
holds its health token `kinbot/<robot>/health/<name>` (a fleet's `<name>@<robot>` instance: its
robot's; a site node: the first robot's). `values["robots"]` (comma-separated, default
`values["robot"]`) is the fleet. What a node still waits for comes from its
stats reply (`waiting_for`). The launcher's own bus session opens once the router listens.
"""

from __future__ import annotations

import json
import os
import random
import socket
import sys
import threading
import time
from typing import IO, Any

from common.bus import Bus, Reply, open_bus
from common.errors import BusError
from common.messages import Stats
from services.launch.graph import Graph, Instance, input_hz_arg, peers, recorded_exprs
from services.launch.supervisor import Child, Supervisor


class NotReady(RuntimeError):
    pass


def endpoint_port(endpoint: str) -> tuple[str, int]:
    """("127.0.0.1", 7447) of "tcp/127.0.0.1:7447"."""
    host, _, port = endpoint.split("/", 1)[-1].rpartition(":")
    return host.strip("[]") or "127.0.0.1", int(port)


def listening(endpoint: str) -> bool:
    try:
        with socket.create_connection(endpoint_port(endpoint), timeout=0.5):
            return True
    except OSError:
        return False


class Readiness:
    """Answers `ready(child)` and `why(child)` for the supervisor from one bus session."""

    def __init__(self, graph: Graph, values: dict[str, str], client_config: str | None) -> None:
        self.graph, self.values, self.client_config = graph, values, client_config
        self.router = values["router"]
        self.robot = values["robot"]
        self.robots = fleet(values)
        self.instances = {i.name: i for i in graph.instances(self.robots)}
        # (robot, node) of each health token -> the instance that holds it
        self._token_of = {(i.robot, i.node.name): i.name for i in self.instances.values()}
        self._bus: Bus | None = None
        self._alive: set[str] = set()
        self._polled = 0.0
        self._asked = 0.0  # when the latest answered poll was asked (monotonic s)
        # health token name -> when its appearance was heard (monotonic s), from the
        # liveliness subscriber: a node is seen ready the moment it declares its token
        self._appeared: dict[str, float] = {}
        # set on every token that appears or goes (the supervisor waits on it)
        self.changed = threading.Event()
        # child name -> the start (monotonic s) whose port was seen open: probed once a start
        # (a TLS listener logs a warning for each bare connection)
        self._listening: dict[str, float] = {}
        self._lock = threading.Lock()
        self._closed = False

    def bus(self) -> Bus | None:
        if self._bus is None and not self._closed and listening(self.router):
            try:
                self._bus = open_bus(self.router, self.robot, self.client_config)
                self._bus.watch_alive(self._tokens(), self._on_token)
            except BusError:
                return None
        return self._bus

    def _tokens(self) -> str:
        return f"kinbot/{self.robot if len(self.robots) == 1 else '*'}/health/*"

    def _instance(self, key: str) -> str | None:
        """The instance holding health token `key` (kinbot/<robot>/health/<node>), if any."""
        parts = key.split("/")
        return self._token_of.get((parts[1], parts[-1])) if len(parts) == 4 else None

    def _on_token(self, key: str, alive: bool) -> None:
        name = self._instance(key)
        if name is None:
            return
        with self._lock:
            if alive:
                self._appeared[name] = time.monotonic()
            else:
                self._appeared.pop(name, None)
        self.changed.set()

    def alive(self) -> set[str]:
        """Health token names, polled at most every 0.5 s."""
        with self._lock:
            if time.monotonic() - self._polled >= 0.5:
                asked = time.monotonic()
                bus = self.bus()
                if bus is not None:
                    keys = bus.alive(self._tokens(), 1.0)
                    self._alive = {n for k in keys if (n := self._instance(k)) is not None}
                    self._asked = asked
                self._polled = time.monotonic()
            return set(self._alive)

    def ready(self, c: Child) -> bool:
        node = self.instances[c.name].node
        if node.ready == "listening":
            if self._listening.get(c.name) != c.started_at and listening(self.router):
                self._listening[c.name] = c.started_at
            return self._listening.get(c.name) == c.started_at
        with self._lock:
            if self._appeared.get(c.name, 0.0) > c.started_at:
                return True  # declared after this start: this process's token
        # the poll catches a token whose appearance the subscriber could not tell apart from
        # the previous process's (a restart before the old token was withdrawn); a token seen
        # before this start may be the killed process's, not yet withdrawn
        alive = self.alive()
        return c.name in alive and self._asked > c.started_at

    def why(self, c: Child) -> str:
        inst = self.instances[c.name]
        node = inst.node
        if node.ready == "listening":
            return f"a listener on {self.router}"
        bus = self.bus()
        if bus is None:
            return f"the router on {self.router}"
        try:
            replies: list[Reply[Stats]] = bus.get(
                f"kinbot/{inst.robot}/{node.name}/stats", "Stats", timeout_s=1.0
            )
        except BusError:
            replies = []
        for r in replies:
            if r.msg is not None and r.msg.get("waiting_for"):
                return str(r.msg["waiting_for"])
        return "its health token (no stats reply yet: still starting)"

    def close(self) -> None:
        """Close the session; before the nodes stop, so that no token callback can run while
        the router goes away or the interpreter exits (a late one aborted the launcher)."""
        self._closed = True
        if self._bus is not None:
            self._bus.close()
            self._bus = None


def fleet(values: dict[str, str]) -> list[str]:
    """The robots of a launch: `values["robots"]` (comma-separated), else `values["robot"]`."""
    return [r for r in values.get("robots", values["robot"]).split(",") if r]


def instance_argv(
    inst: Instance, values: dict[str, str], robots: list[str], graph: Graph
) -> list[str]:
    """One instance's command: its robot's keys, with its `fleet:` arguments in a fleet ({peers}:
    the other robots); a site node of a fleet dropping what it drops (and subscribing to what it
    records) for every robot."""
    mine = {**values, "robot": inst.robot, "robots": json.dumps(robots), "user": inst.name}
    mine["peers"] = peers(robots, inst.robot)
    if len(robots) > 1 and inst.node.per == "robot" and "state" in values:
        mine["state"] = f"{values['state']}/{inst.robot}"  # each robot its own saved state
    many = len(robots) > 1 and inst.node.per == "site"
    argv = inst.node.argv(mine, fleet=len(robots) > 1)
    cap = input_hz_arg(inst.node.input_hz, mine, robots if many else [inst.robot])
    if cap:
        argv += ["--cfg", cap]
    if many and inst.node.drops:  # a later --set exclude=[] (--record-all) still wins
        exprs = recorded_exprs(graph.catalogue, inst.node.drops)
        for name, keys in (("exclude", inst.node.drops), ("subscribe", exprs)):
            every = sorted({k.format(**{**mine, "robot": r}) for k in keys for r in robots})
            argv += ["--set", f"{name}={json.dumps(every)}"]
    return argv


def children(
    graph: Graph,
    values: dict[str, str],
    extra: dict[str, list[str]] | None = None,
    shuffle_seed: int | None = None,
    max_delay_s: float = 10.0,
) -> list[Child]:
    """One Child per instance of a node. With `shuffle_seed`, the needs are ignored and each
    starts after a seeded random delay in [0, max_delay_s] (a start-order test). `extra` (by
    node name) goes to every instance of that node."""
    rng = random.Random(shuffle_seed)
    robots = fleet(values)
    out = []
    for inst in graph.instances(robots):
        more = (extra or {}).get(inst.name, (extra or {}).get(inst.node.name, []))
        argv = [sys.executable, *instance_argv(inst, values, robots, graph), *more]
        shuffled = shuffle_seed is not None
        out.append(
            Child(
                inst.name,
                argv,
                needs=[] if shuffled else list(inst.needs),
                stop_s=inst.node.stop_s,
                stops_last=inst.node.stops_last,
                nice=inst.node.nice,
                delay_s=rng.uniform(0.0, max_delay_s) if shuffled else 0.0,
            )
        )
    if shuffle_seed is not None:
        rng.shuffle(out)
    return out


# glibc raises its mmap threshold after the first large free, from then on keeping freed
# multi-MB temporaries (numpy arrays) in the heap: the localiser grew by ~30 MB over a drive.
# A fixed 1 MiB threshold hands them back; frames and smaller arrays stay in the heap.
MMAP_THRESHOLD_B = 1 << 20

# Each node is one event loop and the nodes share the laptop's few cores, so one BLAS thread
# per node: OpenBLAS's extra worker spins after it starts, ~0.1 CPU s per node at import
# (1.1 CPU s of a start-up that is bound by CPU), and no node's matrices are large enough to
# gain from a second thread.
NODE_ENV = {"MALLOC_MMAP_THRESHOLD_": str(MMAP_THRESHOLD_B), "OPENBLAS_NUM_THREADS": "1"}


def node_env() -> dict[str, str]:
    """What the launcher adds to each node's environment (an operator's own setting wins)."""
    return {k: v for k, v in NODE_ENV.items() if k not in os.environ}


class Stack:
    """A running profile: supervisor thread + readiness. Always `close()` it."""

    def __init__(
        self,
        graph: Graph,
        values: dict[str, str],
        out: IO[str] | Any = None,
        extra: dict[str, list[str]] | None = None,
        client_config: str | None = None,
        shuffle_seed: int | None = None,
        max_delay_s: float = 10.0,
    ) -> None:
        self.graph = graph
        self.readiness = Readiness(graph, values, client_config)
        kids = children(graph, values, extra, shuffle_seed, max_delay_s)
        self.sup = Supervisor(
            kids,
            out=out or sys.stdout,
            env=node_env(),
            ready=self.readiness.ready,
            why=self.readiness.why,
            wake=self.readiness.changed,
            before_stop=self.readiness.close,
        )
        self.stop = threading.Event()
        self._thread = threading.Thread(target=self.sup.run, args=(self.stop,), daemon=True)

    def start(self) -> None:
        self._thread.start()

    def child(self, name: str) -> Child:
        return self.sup.child(name)

    def wait_ready(self, deadline_s: float) -> float:
        """Seconds until every node was ready; NotReady names the ones that are not."""
        t0 = time.monotonic()
        if self.sup.all_ready.wait(deadline_s):
            return time.monotonic() - t0
        late = []
        pending = self.sup.pending()
        for c in self.sup.not_ready():
            if c.started_once:
                late.append(f"{c.name} (waiting for {self.readiness.why(c)})")
            else:
                late.append(f"{c.name} (not started: needs {', '.join(pending[c.name])})")
        raise NotReady(f"not ready after {deadline_s:.0f} s: {'; '.join(late)}")

    def close(self) -> None:
        self.stop.set()
        self.readiness.changed.set()
        if self._thread.is_alive():
            self._thread.join()
        else:
            self.sup.stop_all()
        self.readiness.close()
