"""The process graph's contract: every consumed key has its declared producer with the same
schema, the schemas agree with the keys they name, profiles start in dependency order, and the
README's key table is the one the graph generates."""

from __future__ import annotations

import importlib.util

import pytest

from common import schemas
from common.errors import ConfigError
from services.launch import keytable
from services.launch.graph import GRAPH, PROFILES, load_graph, load_profile, recorded_exprs

NODES, SHARED = load_graph()
VALUES = {"robot": "r7", "site": "lab"}


def flag_values(argv: list[str] | tuple[str, ...], flag: str) -> list[str]:
    """What follows each `flag` in a command line."""
    return [argv[i + 1] for i, a in enumerate(argv) if a == flag]


def producers(key: str) -> dict[str, str]:
    return {n.name: s for n in NODES.values() for k, s in n.outputs().items() if k == key}


def answerers(key: str) -> dict[str, str]:
    return {n.name: s for n in NODES.values() for k, s in n.keys("answers").items() if k == key}


def consumed() -> list[tuple[str, str, str, str]]:
    out = []
    for n in NODES.values():
        for kind in ("subscribes", "queries"):
            out += [(n.name, kind, k, s) for k, s in n.keys(kind).items() if s != "*"]
    return out


@pytest.mark.parametrize(("node", "kind", "key", "schema"), consumed())
def test_every_consumed_key_has_its_declared_producer_with_the_same_schema(node, kind, key, schema):
    key = key.replace("{peer}", "{robot}")  # another robot's key is the same node's output
    found = producers(key) if kind == "subscribes" else answerers(key)
    assert found, f"{node} {kind} {key}, which no node declares"
    assert set(found.values()) == {schema}, f"{node} {kind} {key} as {schema}; declared {found}"
    if kind == "subscribes" and len(found) > 1:
        assert key in SHARED, f"{key} has producers {sorted(found)} but is not in `shared`"


def test_a_key_has_exactly_one_producer_unless_it_is_declared_shared():
    keys = {k for n in NODES.values() for k in n.outputs()}
    for key in keys:
        prod = sorted(producers(key))
        if key in SHARED:
            assert sorted(SHARED[key]) == prod, (key, prod)
        else:
            assert len(prod) == 1, (key, prod)


def test_every_declared_schema_exists_and_names_the_keys_it_is_sent_on():
    for n in NODES.values():
        for kind in ("publishes", "events", "subscribes", "queries"):
            for key, name in n.keys(kind, VALUES).items():
                if name == "*":
                    continue
                assert schemas.get(name).name == name
                assert schemas.for_key(key).name == name, (n.name, kind, key)


def test_every_profile_starts_each_node_after_the_nodes_it_needs():
    profiles = sorted(p.stem for p in PROFILES.glob("*.yaml"))
    assert {"all-in-one", "split-robot", "split-offboard"} <= set(profiles)
    used = set()
    for prof in profiles:
        g = load_profile(prof)
        order = [n.name for n in g.start_order()]
        assert order[0] == "router", prof
        for i, name in enumerate(order):
            assert all(order.index(m) < i for m in g.local_needs(g.nodes[name])), (prof, name)
        for node in g.nodes.values():
            module = node.cmd[node.cmd.index("-m") + 1]
            assert importlib.util.find_spec(module) is not None, (prof, node.name, module)
        used |= set(order)
    assert used == {n for n, node in NODES.items() if not node.external}


def test_all_in_one_runs_every_node_once_and_the_split_profiles_share_them_out():
    everything = set(load_profile("all-in-one").nodes)
    robot, offboard = (
        set(load_profile("split-robot").nodes),
        set(load_profile("split-offboard").nodes),
    )
    # each machine has its router, and its recorder (nothing the robot does is lost with the link)
    assert robot & offboard == {"router", "recorder"}
    assert (robot | offboard) == everything


def test_a_bad_graph_is_refused_with_the_node_named(tmp_path):
    bad = tmp_path / "graph.yaml"
    bad.write_text("nodes:\n  a: {cmd: [-m, x], needs: [ghost]}\n")
    with pytest.raises(ConfigError, match="a needs ghost"):
        load_graph(bad)
    bad.write_text("nodes:\n  a: {cmd: [-m, x], publishes: {}, colour: red}\n")
    with pytest.raises(ConfigError, match="unknown fields"):
        load_graph(bad)
    with pytest.raises(ConfigError, match="no launch profile 'nope'"):
        load_profile("nope", GRAPH)


def test_the_readme_key_table_is_the_one_the_graph_generates():
    table = keytable.readme_table(keytable.README.read_text())
    assert table == keytable.markdown(), "run: python -m services.launch.keytable --write"


def test_the_recorder_drops_the_simulators_raw_depth_by_default():
    from common.config import parse_overrides

    rec = NODES["recorder"]
    assert rec.drops == ("kinbot/sim/{robot}/depth",)
    # what it drops is something it subscribes to, and depth capture's copy is recorded
    assert rec.drops[0] in NODES["sim"].outputs() and "kinbot/**" in rec.keys("subscribes")
    assert "kinbot/{robot}/depth" in NODES["depth_capture"].outputs()
    # the offboard PC's recorder leaves the robot's depth to the robot's: the link carries none
    offboard = ("kinbot/sim/{robot}/depth", "kinbot/{robot}/depth")
    for profile, drops in (
        ("all-in-one", rec.drops),
        ("split-robot", rec.drops),
        ("split-offboard", offboard),
    ):
        argv = (
            load_profile(profile)
            .nodes["recorder"]
            .argv({**VALUES, "recording": "x.mcap", "router": "tcp/127.0.0.1:1", "secrets": "s"})
        )
        sets = flag_values(argv, "--set")
        got = parse_overrides(sets)
        assert got["exclude"] == [d.format(**VALUES) for d in drops], argv
        assert got["subscribe"] == [e.format(**VALUES) for e in recorded_exprs(NODES, drops)]
        # `--record-all` appends empty lists: the later --set wins
        over = parse_overrides([*sets, "exclude=[]", "subscribe=[]"])
        assert (over["exclude"], over["subscribe"]) == ([], [])


def test_the_recorder_keeps_depth_at_10_hz_by_default_and_every_frame_when_told():
    """A robot's recording stays near 0.25 MB/s: depth (lossless) at 10 Hz, every other key
    at its rate; `--record-all` and a mapping run (the 3-D map is built from the frames) keep
    every frame."""
    from common.config import parse_overrides
    from services.launch.__main__ import record_all_args

    assert NODES["recorder"].thins == {"kinbot/*/depth": 10.0}
    values = {**VALUES, "recording": "x.mcap", "router": "tcp/127.0.0.1:1", "secrets": "s"}

    def settings(profile: str, record_all: bool = False) -> dict:
        g = load_profile(profile)
        extra = record_all_args(g).get("recorder", []) if record_all else []
        argv = g.nodes["recorder"].argv(values, extra)
        return parse_overrides(flag_values(argv, "--set"))

    for profile in ("all-in-one", "split-robot", "split-offboard"):
        assert settings(profile)["rate_limits"] == {"kinbot/*/depth": 10}, profile
        assert settings(profile, record_all=True)["rate_limits"] == {}, profile
    assert "rate_limits" not in settings("explore")


def test_a_bad_rate_for_the_recorder_is_refused_with_the_node_named(tmp_path):
    bad = tmp_path / "graph.yaml"
    bad.write_text('nodes:\n  rec: {cmd: [-m, x], thins: {"kinbot/*/depth": 0}}\n')
    with pytest.raises(ConfigError, match="rec: thins must map key expressions to Hz > 0"):
        load_graph(bad)


def test_the_recorder_subscribes_to_every_declared_output_but_never_to_what_it_drops():
    """The router sends the recorder only what it records: each declared output reaches it
    through exactly one of its expressions, a dropped key through none."""
    import zenoh

    exprs = [
        zenoh.KeyExpr(e.format(**VALUES)) for e in recorded_exprs(NODES, NODES["recorder"].drops)
    ]
    dropped = {d.format(**VALUES) for d in NODES["recorder"].drops}
    assert dropped
    for n in NODES.values():
        for key in n.outputs(VALUES):
            hits = [e for e in exprs if e.intersects(zenoh.KeyExpr(key))]
            assert len(hits) == (0 if key in dropped else 1), (key, hits)
    # keys nobody declared beside the declared ones are recorded too
    assert any(e.intersects(zenoh.KeyExpr("kinbot/r7/something/new")) for e in exprs)


@pytest.mark.parametrize("profile", sorted(p.stem for p in PROFILES.glob("*.yaml")))
def test_every_service_of_every_profile_is_told_where_the_bus_is(profile):
    """A profile that replaces a node's command must give it the bus flags itself (a node
    without them dials zenoh's default 7447 and never becomes ready)."""
    g = load_profile(profile)
    for n in g.nodes.values():
        if n.ready == "health":
            assert "--connect" in n.cmd or "--config" in n.cmd, (profile, n.name, n.cmd)


def test_a_node_takes_its_capped_inputs_from_zenoh_at_their_rate_for_each_robot():
    """`input_hz` becomes zenoh's ingress downsampling, one rule per robot (zenoh keeps one
    rate per rule: a fleet's planner at 5 Hz per robot, not 5 Hz shared by all)."""
    import json

    from services.launch.bringup import instance_argv

    values = {**VALUES, "router": "tcp/127.0.0.1:1", "map": "m", "state": "s", "world": "w"}
    g = load_profile("all-in-one")

    def rules(name: str, robots: list[str]) -> list[tuple[str, float]]:
        inst = next(i for i in g.instances(robots) if i.name == name)
        argv = instance_argv(inst, values, robots, g)
        cfgs = flag_values(argv, "--cfg")
        down = [c.partition(":")[2] for c in cfgs if c.startswith("downsampling:")]
        if not down:
            return []
        (item,) = json.loads(down[0])
        assert item["flows"] == ["ingress"] and item["messages"] == ["put"]
        return [(r["key_expr"], r["freq"]) for r in item["rules"]]

    assert rules("planner", ["r7"]) == [("kinbot/r7/pose", 5.0)]
    assert rules("planner", ["r1", "r2"]) == [("kinbot/r1/pose", 5.0), ("kinbot/r2/pose", 5.0)]
    assert set(rules("console", ["r7"])) == {("kinbot/r7/pose", 5.0), ("kinbot/r7/obstacle", 5.0)}
    # the control path takes every pose
    assert rules("navigator", ["r7"]) == [] and rules("obstacle_watch", ["r7"]) == []
    assert rules("navigator@r2", ["r1", "r2"]) == []


def test_a_cap_on_a_key_the_node_does_not_take_is_refused(tmp_path):
    bad = tmp_path / "graph.yaml"
    bad.write_text(
        "nodes:\n  p: {cmd: [-m, x], subscribes: {kinbot/a: A}, input_hz: {kinbot/b: 5}}\n"
    )
    with pytest.raises(ConfigError, match="p: input_hz names kinbot/b, not one of its inputs"):
        load_graph(bad)


@pytest.mark.parametrize("profile", sorted(p.stem for p in PROFILES.glob("*.yaml")))
def test_shared_memory_is_on_only_where_depth_frames_pass(profile):
    """Each service is told whether zenoh's shared memory is on: on for the nodes that move
    depth frames, off elsewhere (its watchdog threads cost every process wake-ups)."""
    g = load_profile(profile)
    for n in g.nodes.values():
        if n.ready != "health" or "--connect" not in n.cmd:
            continue
        cfgs = flag_values(n.cmd, "--cfg")
        shm = [c for c in cfgs if c.startswith("transport/shared_memory/enabled:")]
        want = "true" if n.name in FRAMES else "false"
        # a command a profile replaces keeps the client config's default: on
        ok = [[f"transport/shared_memory/enabled:{want}"], *([[]] if want == "true" else [])]
        assert shm in ok, (profile, n.name)


FRAMES = {"sim", "depth_capture", "obstacle_watch", "recorder", "foxglove_bridge"}
