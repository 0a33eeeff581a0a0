"""Robot names of a fleet: `--robots r1,r2,r3`, `ROBOTS=3` (r1..r3).

A robot's name is one segment of its keys (`kinbot/<robot>/...`, `kinbot/sim/<robot>/...`), so
it is a plain lower-case word, and never one of the segments the site and the simulator use.
"""

from __future__ import annotations

import re

from common.errors import ConfigError

NAME = re.compile(r"^[a-z][a-z0-9_]{0,31}$")
RESERVED = ("site", "sim")  # kinbot/site/..., kinbot/sim/...
MAX_ROBOTS = 64


def check_name(name: str) -> str:
    if not NAME.match(name):
        raise ConfigError(
            f"robot name {name!r}: a lower-case letter, then letters, digits or _ (at most 32)"
        )
    if name in RESERVED:
        raise ConfigError(f"robot name {name!r} is taken by the kinbot/{name}/... keys")
    return name


def parse_robots(text: str) -> list[str]:
    """`"r1,r2,r3"` -> ["r1", "r2", "r3"]; a bare count `"3"` means r1..r3."""
    text = text.strip()
    if text.isdigit():
        n = int(text)
        if not 1 <= n <= MAX_ROBOTS:
            raise ConfigError(f"robots: a count from 1 to {MAX_ROBOTS}, got {n}")
        return [f"r{i}" for i in range(1, n + 1)]
    names = [check_name(p.strip()) for p in text.split(",") if p.strip()]
    if not names:
        raise ConfigError("robots: no robot named")
    if len(set(names)) != len(names):
        raise ConfigError(f"robots: a name given twice in {text!r}")
    if len(names) > MAX_ROBOTS:
        raise ConfigError(f"robots: at most {MAX_ROBOTS}, got {len(names)}")
    return names
