from dataclasses import dataclass
from pathlib import Path

import pytest

from common import config
from common.errors import ConfigError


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


def test_shipped_params_file_parses():
    assert isinstance(config.read_params(), dict)
