"""The process graph (deploy/graph.yaml) and the launch profiles that pick nodes from it.

    g = load_profile("all-in-one")
    for node in g.start_order(): node.argv(values)

A `Node` is one process: its command, what it publishes, subscribes to, queries and answers
(key -> schema name), the nodes it needs ready before it starts, how its readiness shows and its
stop budget. A profile (deploy/launch/<profile>.yaml) lists nodes and may replace a node's
command (`cmd:`) or a recorder's `drops:`, add arguments (`args:`), give every service a client config
(`client_config:`) and set the launcher's default values (`defaults:`, e.g. its router
endpoint). Everything that starts the stack reads it from here.

A fleet (`robots`: more than one) runs each `per: robot` node once per robot, as the instance
`<node>@<robot>` with that robot's keys; every other node runs once for the site. Either adds
its `fleet:` arguments. A `{peer}` key is each of the fleet's other robots' (`fill`): none for
one robot. One robot: one instance per node, named as the node.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from common.errors import ConfigError
from common.paths import ROOT

GRAPH = ROOT / "deploy" / "graph.yaml"
PROFILES = ROOT / "deploy" / "launch"
KINDS = ("publishes", "events", "subscribes", "queries", "answers")
NODE_KEYS = {
    *KINDS,
    "watches",
    "drops",
    "thins",
    "input_hz",
    "cmd",
    "needs",
    "ready",
    "stop_s",
    "stops_last",
    "external",
    "nice",
    "per",
    "fleet",
}
PER = ("site", "robot")
FRAME_SCHEMA = "DepthFrame"


@dataclass(frozen=True)
class Node:
    name: str
    cmd: tuple[str, ...] = ()
    needs: tuple[str, ...] = ()
    ready: str = "health"  # "health": holds kinbot/<robot>/health/<name>; "listening": its port
    stop_s: float = 5.0  # SIGTERM, then SIGKILL after this long
    stops_last: bool = False  # stopped after every node but the ones it needs (the recorder)
    external: bool = False  # people and their tools: declared, never started
    io: dict[str, dict[str, str]] = field(default_factory=dict)  # kind -> key -> schema
    watches: tuple[str, ...] = ()  # liveliness tokens it follows (key expressions)
    drops: tuple[str, ...] = ()  # the recorder: keys it subscribes to but does not record
    thins: dict[str, float] = field(default_factory=dict)  # the recorder: key expression -> Hz
    # inputs it takes at most so many times a second (key -> Hz): dropped by zenoh on arrival
    input_hz: dict[str, float] = field(default_factory=dict)
    nice: int = 0  # its scheduling priority lowered by this much (0..19): the UI, the recorder
    per: str = "site"  # "robot": one instance per robot of a fleet
    fleet: tuple[str, ...] = ()  # its extra arguments when it runs in a fleet

    @property
    def moves_frames(self) -> bool:
        """Whether depth frames (large: 150 kB) pass through it, in or out: zenoh's shared
        memory is on for it, off elsewhere (its watchdog threads wake ~50 times a second)."""
        return any(
            s in (FRAME_SCHEMA, "*")
            for kind in ("publishes", "subscribes")
            for s in self.io.get(kind, {}).values()
        )

    def keys(self, kind: str, values: dict[str, str] | None = None) -> dict[str, str]:
        """The keys of one kind ("publishes", ...), with {robot}/{site} filled when given (and
        a {peer} key once per other robot of the fleet: `fill`)."""
        out = self.io.get(kind, {})
        return {f: s for k, s in out.items() for f in fill(k, values)} if values else dict(out)

    def outputs(self, values: dict[str, str] | None = None) -> dict[str, str]:
        return {**self.keys("publishes", values), **self.keys("events", values)}

    def argv(
        self, values: dict[str, str], extra: list[str] | None = None, fleet: bool = False
    ) -> list[str]:
        """The command's arguments (after the interpreter), placeholders filled; with `fleet`,
        its `fleet:` arguments too."""
        try:
            args = [*self.cmd, *(self.fleet if fleet else ())]
            filled = {"user": self.name, "login": "", **values}  # one robot's login by default
            return [str(a).format(**filled) for a in args] + list(extra or [])
        except KeyError as e:
            raise ConfigError(f"node {self.name}: no value for {{{e.args[0]}}}") from None


def fill(key: str, values: dict[str, str]) -> list[str]:
    """`key` with its placeholders filled from `values`. A `{peer}` key is another robot's of
    the fleet: once per name of `values["peers"]` (a JSON list), none without (one robot)."""
    if "{peer}" not in key:
        return [key.format(**values)]
    return [key.format(**values, peer=p) for p in json.loads(values.get("peers") or "[]")]


def peers(robots: list[str], robot: str) -> str:
    """The `peers` value of `robot`'s instance: the fleet's other robots, a JSON list."""
    return json.dumps([r for r in robots if r != robot])


@dataclass(frozen=True)
class Instance:
    """One process of a launch: a node, for one robot (`per: robot`) or for the site (then
    `robot` is the fleet's first robot, whose keys hold its health token and stats)."""

    name: str
    node: Node
    robot: str
    needs: tuple[str, ...] = ()  # instance names


def instance_name(node: Node, robot: str, robots: list[str]) -> str:
    return f"{node.name}@{robot}" if node.per == "robot" and len(robots) > 1 else node.name


@dataclass(frozen=True)
class Graph:
    name: str
    nodes: dict[str, Node]  # the profile's nodes, in the profile's order
    catalogue: dict[str, Node]  # every declared node, external ones included
    shared: dict[str, tuple[str, ...]]  # key -> its producers, where there are several on purpose
    client_config: str | None = None  # the profile's client config per user ("{name}" in it)
    defaults: dict[str, str] = field(default_factory=dict)  # the profile's launcher values

    def start_order(self) -> list[Node]:
        """The profile's nodes, each after the nodes it needs that run in this profile."""
        done: list[str] = []
        visiting: set[str] = set()

        def visit(n: str) -> None:
            if n in done or n not in self.nodes:
                return
            if n in visiting:
                raise ConfigError(f"{self.name}: needs form a cycle through {n}")
            visiting.add(n)
            for m in self.nodes[n].needs:
                visit(m)
            visiting.discard(n)
            done.append(n)

        for n in self.nodes:
            visit(n)
        return [self.nodes[n] for n in done]

    def local_needs(self, node: Node) -> list[str]:
        """The needs of `node` that this profile starts (the others run on another machine)."""
        return [n for n in node.needs if n in self.nodes]

    def instances(self, robots: list[str]) -> list[Instance]:
        """The processes of this profile for a fleet, in start order: a `per: robot` node once
        per robot (needing its own robot's instances), every other node once."""
        out = []
        for node in self.start_order():
            for robot in robots if node.per == "robot" else robots[:1]:
                needs = []
                for m in self.local_needs(node):
                    need = self.nodes[m]
                    # a robot's node needs its own robot's; a site node needs every robot's
                    of = (
                        robots[:1]
                        if need.per == "site"
                        else [robot]
                        if node.per == "robot"
                        else robots
                    )
                    needs += [instance_name(need, r, robots) for r in of]
                out.append(Instance(instance_name(node, robot, robots), node, robot, tuple(needs)))
        return out

    def producers(self, key: str) -> list[Node]:
        """Declared nodes (external included) that publish `key` (unfilled form)."""
        return [n for n in self.catalogue.values() if key in n.outputs()]

    def answerers(self, key: str) -> list[Node]:
        return [n for n in self.catalogue.values() if key in n.keys("answers")]


def _node(name: str, spec: dict[str, Any]) -> Node:
    unknown = set(spec) - NODE_KEYS
    if unknown:
        raise ConfigError(f"graph node {name}: unknown fields {sorted(unknown)}")
    if not spec.get("external") and not spec.get("cmd"):
        raise ConfigError(f"graph node {name}: no cmd")
    io = {k: {str(key): str(s) for key, s in (spec.get(k) or {}).items()} for k in KINDS}
    nice = spec.get("nice", 0)
    if not isinstance(nice, int) or isinstance(nice, bool) or not 0 <= nice <= 19:
        raise ConfigError(f"graph node {name}: nice {nice!r} must be an integer within 0..19")
    return Node(
        name=name,
        cmd=tuple(str(a) for a in spec.get("cmd", [])),
        needs=tuple(spec.get("needs", [])),
        ready=str(spec.get("ready", "health")),
        stop_s=float(spec.get("stop_s", 5.0)),
        stops_last=bool(spec.get("stops_last")),
        external=bool(spec.get("external")),
        io=io,
        watches=tuple(str(k) for k in spec.get("watches") or ()),
        drops=tuple(str(k) for k in spec.get("drops") or ()),
        thins=_rates(name, "thins", spec.get("thins")),
        input_hz=_input_hz(name, spec.get("input_hz"), io["subscribes"]),
        nice=nice,
        per=_per(name, spec.get("per", "site")),
        fleet=tuple(str(a) for a in spec.get("fleet") or ()),
    )


def _rates(name: str, field_name: str, spec: Any) -> dict[str, float]:
    if not spec:
        return {}
    if not isinstance(spec, dict) or not all(
        isinstance(hz, (int, float)) and not isinstance(hz, bool) and hz > 0 for hz in spec.values()
    ):
        raise ConfigError(f"graph node {name}: {field_name} must map key expressions to Hz > 0")
    return {str(k): float(hz) for k, hz in spec.items()}


def _input_hz(name: str, spec: Any, subscribes: dict[str, str]) -> dict[str, float]:
    rates = _rates(name, "input_hz", spec)
    for key in rates:
        if key not in subscribes:
            raise ConfigError(f"graph node {name}: input_hz names {key}, not one of its inputs")
    return rates


def input_hz_arg(rates: dict[str, float], values: dict[str, str], robots: list[str]) -> str:
    """The zenoh setting (a `--cfg`) that drops, on arrival, what a node takes more often than
    `rates` says (key -> Hz), with one rule per robot of `robots` (zenoh keeps one rate per
    rule) and the other placeholders from `values`; "" when no rule is left."""
    rules = [
        {"key_expr": k, "freq": hz}
        for key, hz in rates.items()
        for r in (robots if "{robot}" in key else robots[:1])
        for k in fill(key, {**values, "robot": r})
    ]
    if not rules:  # only {peer} keys, and one robot
        return ""
    conf = [{"flows": ["ingress"], "messages": ["put"], "rules": rules}]
    return "downsampling:" + json.dumps(conf)


def rate_limits_arg(thins: dict[str, float]) -> str:
    """The recorder's `rate_limits` setting of `thins`, the JSON object's own braces doubled
    for the placeholder filling of commands (the key expressions' {robot} stay placeholders)."""
    return f"rate_limits={{{{{json.dumps(thins)[1:-1]}}}}}"


def _per(name: str, per: Any) -> str:
    if per not in PER:
        raise ConfigError(f"graph node {name}: per must be one of {', '.join(PER)}, got {per!r}")
    return str(per)


def load_graph(path: Path = GRAPH) -> tuple[dict[str, Node], dict[str, tuple[str, ...]]]:
    spec = yaml.safe_load(path.read_text())
    nodes = {name: _node(name, s or {}) for name, s in spec["nodes"].items()}
    for n in nodes.values():
        for m in n.needs:
            if m not in nodes:
                raise ConfigError(f"graph node {n.name} needs {m}, which is not declared")
    shared = {k: tuple(v) for k, v in (spec.get("shared") or {}).items()}
    return nodes, shared


def recorded_exprs(catalogue: dict[str, Node], drops: tuple[str, ...]) -> list[str]:
    """What a recorder that drops `drops` subscribes to, so that the router never sends it the
    dropped keys (the simulator's raw depth, 4.6 MB/s): for every declared output, the widest
    `prefix/**` holding none of `drops` (chunks compared as written, placeholders included),
    so keys nobody declared beside it are recorded too. Nested expressions are merged: no
    sample reaches two of them."""
    dropped = [d.split("/") for d in drops]
    wide: set[str] = set()
    for key in sorted({k for n in catalogue.values() for k in n.outputs()}):
        chunks = key.split("/")
        for i in range(1, len(chunks) + 1):
            if not any(d[:i] == chunks[:i] for d in dropped):
                wide.add("/".join(chunks[:i]) + "/**")
                break
    return sorted(w for w in wide if not any(w != v and w.startswith(v[:-2]) for v in wide))


def profile_path(profile: str) -> Path:
    return PROFILES / f"{profile}.yaml"


def load_profile(profile: str, graph: Path = GRAPH) -> Graph:
    """The nodes of `profile` with its command replacements and extra arguments applied."""
    path = profile_path(profile)
    if not path.exists():
        names = ", ".join(sorted(p.stem for p in PROFILES.glob("*.yaml")))
        raise ConfigError(f"no launch profile {profile!r} (profiles: {names})")
    catalogue, shared = load_graph(graph)
    spec = yaml.safe_load(path.read_text()) or {}
    client = spec.get("client_config")
    nodes: dict[str, Node] = {}
    for name in spec.get("nodes", []):
        if name not in catalogue or catalogue[name].external:
            raise ConfigError(f"profile {profile}: {name!r} is not a node of {graph.name}")
        n = catalogue[name]
        over = (spec.get("override") or {}).get(name, {})
        cmd = tuple(str(a) for a in over.get("cmd", n.cmd))
        if n.ready == "health" and "cmd" not in over:  # every service: the bus flags
            cmd += ("--connect", "{router}", "--robot", "{robot}")
            shm = "true" if n.moves_frames else "false"
            cmd += ("--cfg", f"transport/shared_memory/enabled:{shm}")
        if client and n.ready == "health" and "cmd" not in over:
            # {user}: the instance's name (a fleet's navigator@r2), filled at the launch
            cmd += ("--config", str(client).replace("{name}", "{user}"))
        drops = tuple(str(k) for k in over.get("drops", n.drops))
        if drops:  # json: a list the --set parser reads whatever the key expressions hold
            cmd += ("--set", f"exclude={json.dumps(list(drops))}")
            cmd += ("--set", f"subscribe={json.dumps(recorded_exprs(catalogue, drops))}")
        thins = _rates(name, "thins", over["thins"]) if "thins" in over else n.thins
        if thins:
            cmd += ("--set", rate_limits_arg(thins))
        cmd += tuple(str(a) for a in over.get("args", []))
        nodes[name] = dataclasses.replace(n, cmd=cmd, drops=drops, thins=thins)
    defaults = {str(k): str(v) for k, v in (spec.get("defaults") or {}).items()}
    return Graph(profile, nodes, catalogue, shared, client, defaults)
