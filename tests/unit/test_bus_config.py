"""The zenoh config a bus opens with: file, endpoints, overrides and mode, without a session."""

from __future__ import annotations

import json

import pytest

from common.bus import DEPLOY_ZENOH, zenoh_config
from common.errors import BusError


def get(conf, key: str):  # type: ignore[no-untyped-def]
    return json.loads(conf.get_json(key))


def test_endpoints_overrides_and_mode_land_in_the_config():
    conf = zenoh_config(connect="tcp/127.0.0.1:7447")  # one endpoint as a plain string
    assert get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7447"]
    assert get(conf, "mode") == "client"  # deploy/zenoh/client.json5
    conf = zenoh_config(
        DEPLOY_ZENOH / "router.json5",
        ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"],
        ["tcp/127.0.0.1:3"],
        ["scouting/multicast/enabled:false", "transport/auth/usrpwd/user:operator"],
        mode="peer",
    )
    assert get(conf, "connect/endpoints") == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"]
    assert get(conf, "listen/endpoints") == ["tcp/127.0.0.1:3"]
    assert get(conf, "scouting/multicast/enabled") is False
    assert get(conf, "transport/auth/usrpwd/user") == "operator"  # a bare string value
    assert get(conf, "mode") == "peer"


def test_a_bad_override_or_file_is_a_bus_error_that_says_which(tmp_path):
    with pytest.raises(BusError, match="KEY:VALUE, got 'no-colon'"):
        zenoh_config(overrides=["no-colon"])
    bad = tmp_path / "bad.json5"
    bad.write_text("{ this is not json5")
    with pytest.raises(BusError, match=r"bad\.json5"):
        zenoh_config(bad)
