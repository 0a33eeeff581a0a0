import argparse
import functools
import runpy
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from unittest import mock

import pytest
import yaml

from common import config, service
from common.errors import ConfigError
from services.launch.graph import GRAPH, PROFILES, Node, load_graph

DEPLOY = GRAPH.parent


@dataclass(frozen=True)
class DemoConfig:
    rate_hz: float = 10.0
    port: str = "/dev/ttyUSB0"
    retries: int = 3
    enabled: bool = True
    gains: tuple[float, ...] = (1.0, 2.0)


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "params.yaml"
    p.write_text(text)
    return p


def test_block_defaults_and_overrides(tmp_path):
    p = write(tmp_path, "demo:\n  rate_hz: 20\n  retries: 5\nother:\n  x: 1\n")
    cfg = config.load(DemoConfig, "demo", p, config.parse_overrides(["port=/dev/pts/3"]))
    assert cfg == DemoConfig(rate_hz=20.0, port="/dev/pts/3", retries=5)
    assert isinstance(cfg.rate_hz, float)
    assert config.load(DemoConfig, "missing", p) == DemoConfig()


def test_unknown_keys_are_rejected_with_their_name(tmp_path):
    p = write(tmp_path, "demo:\n  rate: 20\n")
    with pytest.raises(ConfigError, match=r"demo: unknown key\(s\) rate"):
        config.load(DemoConfig, "demo", p)


@pytest.mark.parametrize(
    "text", ["demo:\n  retries: 2.5\n", "demo:\n  enabled: 1\n", "demo: [1]\n"]
)
def test_wrong_types_are_rejected(tmp_path, text):
    with pytest.raises(ConfigError):
        config.load(DemoConfig, "demo", write(tmp_path, text))


def test_bad_files(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        config.load(DemoConfig, "demo", tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="YAML"):
        config.load(DemoConfig, "demo", write(tmp_path, "demo: [\n"))
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        config.parse_overrides(["novalue"])


# Every file under deploy/ with one block per service; graph.yaml and the launch profiles are not.
PARAMS_FILES = [config.PARAMS, *sorted((DEPLOY / "localiser").glob("*.yaml"))]
NOT_PARAMS = {GRAPH, *PROFILES.glob("*.yaml")}
VALUES = {
    "router": "tcp/127.0.0.1:7447",
    "robot": "r1",
    "site": "lab",
    "world": "default",
    "map": "maps/default",
    "recording": "recordings/run.mcap",
    "state": "state",
}


class Loaded(BaseException):
    """Raised in place of run_service: how a node's command line would load its config."""

    def __init__(self, name: str, cfg_cls: type, args: argparse.Namespace) -> None:
        self.name, self.cfg_cls, self.cli = name, cfg_cls, args


def _capture(
    name: str, cfg_cls: type, _run: object, args: argparse.Namespace, *_: object, **__: object
) -> int:
    raise Loaded(name, cfg_cls, args)


def node_service(node: Node) -> Loaded:
    """Run the node's own command (from the graph) up to where it would load its config."""
    assert node.cmd[0] == "-m", node.cmd
    module, *argv = node.argv(VALUES)[1:]
    with (
        mock.patch.object(service, "run_service", _capture),
        mock.patch.object(sys, "argv", [module, *argv]),
        warnings.catch_warnings(),
    ):
        warnings.simplefilter("ignore", RuntimeWarning)  # __main__ already imported by a test
        try:
            runpy.run_module(module, run_name="__main__")
        except Loaded as loaded:
            return loaded
    raise AssertionError(f"node {node.name}: {module} never loaded a service config")


@functools.cache
def services() -> dict[str, Loaded]:
    """Each service node of the graph by name, with its config class and command line."""
    nodes, _shared = load_graph()
    out = {}
    for node in nodes.values():
        if node.external or node.ready != "health":  # people's tools, the router
            continue
        loaded = node_service(node)
        assert loaded.name == node.name, f"node {node.name} loads the {loaded.name} block"
        out[node.name] = loaded
    return out


def check_params_file(path: Path) -> None:
    """Load every block of `path` as its service does; ConfigError on any unknown name."""
    known = services()
    for block in config.read_params(path):
        if block not in known:
            raise ConfigError(f"{path}:{block}: no service of that name in {GRAPH.name}")
        s = known[block]
        config.load(s.cfg_cls, block, path, config.parse_overrides(s.cli.set))


def test_every_deploy_yaml_is_a_params_file_or_the_graph_or_a_profile():
    found = set(DEPLOY.rglob("*.yaml"))
    assert found == set(PARAMS_FILES) | NOT_PARAMS


def test_every_service_node_loads_its_defaults_and_its_graph_overrides(tmp_path):
    empty = write(tmp_path, "")
    assert {"localiser", "planner", "recorder", "sim"} <= set(services())
    for name, s in services().items():
        config.load(s.cfg_cls, name, empty, config.parse_overrides(s.cli.set))


@pytest.mark.parametrize("path", PARAMS_FILES, ids=lambda p: str(p.relative_to(DEPLOY)))
def test_shipped_params_files_load_into_their_services_configs(path):
    check_params_file(path)


@pytest.mark.parametrize("block", list(config.read_params()))
def test_a_misspelt_key_in_a_copy_of_params_fails_the_check(tmp_path, block):
    params = config.read_params()
    key = next(iter(params[block]))
    params[block][f"{key}x"] = params[block].pop(key)
    copy = tmp_path / "params.yaml"
    copy.write_text(yaml.safe_dump(params, sort_keys=False))
    with pytest.raises(ConfigError, match=rf":{block}: unknown key\(s\) {key}x;"):
        check_params_file(copy)


def test_a_nested_misspelt_key_fails_the_check(tmp_path):
    params = config.read_params()
    params["localiser"]["filter"]["max_range"] = params["localiser"]["filter"].pop("max_range_m")
    copy = tmp_path / "params.yaml"
    copy.write_text(yaml.safe_dump(params))
    with pytest.raises(ConfigError, match=r"localiser\.filter: unknown key\(s\) max_range;"):
        check_params_file(copy)


def test_a_block_with_no_service_fails_the_check(tmp_path):
    params = config.read_params()
    params["plannr"] = params.pop("planner")
    copy = tmp_path / "params.yaml"
    copy.write_text(yaml.safe_dump(params))
    with pytest.raises(ConfigError, match="plannr: no service of that name"):
        check_params_file(copy)
