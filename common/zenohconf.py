"""A zenoh config from the project's JSON5 files and the bus flags; imports only zenoh, so the
router process (common/router.py) pays for nothing else."""

from __future__ import annotations

import json
from pathlib import Path

import zenoh

from common.errors import BusError
from common.paths import ROOT

DEPLOY_ZENOH = ROOT / "deploy" / "zenoh"
DEFAULT_CONFIG = DEPLOY_ZENOH / "client.json5"

Endpoints = list[str] | tuple[str, ...]


def zenoh_config(
    config: str | Path | None = None,
    connect: str | Endpoints = (),
    listen: Endpoints = (),
    overrides: Endpoints = (),
    mode: str | None = None,
) -> zenoh.Config:
    """A zenoh config: the JSON5 file `config` (default `DEFAULT_CONFIG`), the endpoints to
    connect to and listen on, `overrides` as "KEY:VALUE" (the `--cfg` flag), then `mode`
    ("client", "peer", "router") if given."""
    path = config or DEFAULT_CONFIG
    connect = [connect] if isinstance(connect, str) else list(connect)
    try:
        conf = zenoh.Config.from_file(str(path))
        if connect:
            conf.insert_json5("connect/endpoints", json.dumps(connect))
        if listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
        for item in overrides:
            k, sep, v = item.partition(":")
            if not sep:
                raise BusError(f"--cfg expects KEY:VALUE, got {item!r}")
            try:
                conf.insert_json5(k, v)
            except zenoh.ZError:
                conf.insert_json5(k, json.dumps(v))  # a bare string value
        if mode is not None:
            conf.insert_json5("mode", json.dumps(mode))
    except zenoh.ZError as e:
        raise BusError(f"bad zenoh config ({path}): {e}") from None
    return conf
