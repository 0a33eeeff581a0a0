"""Names of a launch: a recording name no other launch uses, the secrets folder.

Kept free of heavy imports (the launcher imports this; certificates are issued elsewhere)."""

from __future__ import annotations

import itertools
import os
import time
from pathlib import Path

from common.errors import ConfigError
from common.paths import ROOT
from common.recording import recording_parts

DEFAULT_DIR = ROOT / "deploy" / "secrets"  # the split profiles' secrets


def fresh_recording(runs: Path, prefix: str = "up") -> Path:
    """`runs/<prefix>-YYYYmmdd-HHMMSS-<pid>.mcap`: two launches in the same second differ by
    their process id, and a name that already has a file (of any part: a reused pid) gets
    `-2`, `-3`, ... A restarted recorder keeps the name and writes its next part."""
    base = f"{prefix}-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"
    for n in itertools.count(1):
        path = Path(runs) / (f"{base}.mcap" if n == 1 else f"{base}-{n}.mcap")
        if not recording_parts(path):
            return path
    raise AssertionError("unreachable")


def secrets_dir(given: str | Path | None = None) -> Path:
    return Path(given or os.environ.get("KINBOT_SECRETS") or DEFAULT_DIR)


def parse_links(text: str, robots: list[str]) -> dict[str, str]:
    """Where the offboard router reaches each robot's router: `tls/10.0.0.5:7448` (one robot),
    or `r1=tls/10.0.0.5:7448,r2=tls/10.0.0.6:7448` naming every robot once."""
    parts = [p.strip() for p in text.split(",") if p.strip()]
    if len(robots) == 1 and len(parts) == 1 and "=" not in parts[0]:
        return {robots[0]: parts[0]}
    out: dict[str, str] = {}
    for part in parts:
        robot, sep, endpoint = part.partition("=")
        if not sep or "/" not in endpoint:
            raise ConfigError(f"link {part!r}: name the robot, as r1=tls/10.0.0.5:7448")
        if robot not in robots:
            raise ConfigError(f"link {part!r}: {robot} is not one of the robots {robots}")
        if robot in out:
            raise ConfigError(f"link: robot {robot} given twice in {text!r}")
        out[robot] = endpoint
    missing = [r for r in robots if r not in out]
    if missing:
        raise ConfigError(
            f"link: no endpoint for {', '.join(missing)} (one per robot:"
            f" {','.join(f'{r}=tls/HOST:7448' for r in robots)})"
        )
    return out


def fleet_of(secrets: str | Path) -> list[str]:
    """The robots whose own router certificate is in the folder (a split fleet's), sorted."""
    return sorted(p.stem.split("@", 1)[1] for p in Path(secrets).glob("robot@*.pem"))


def robot_login(secrets: str | Path, robot: str) -> str:
    """A robot laptop's users log in as `<node>@<robot>` when the folder holds that robot's
    own router certificate (a split fleet's, `secrets init --robots`): the suffix, or '' for
    a one-robot folder. A fleet's folder without `robot`'s certificates is an error."""
    fleet = fleet_of(secrets)
    if robot in fleet:
        return f"@{robot}"
    if fleet:
        raise ConfigError(
            f"{secrets} holds the split fleet {', '.join(fleet)}'s certificates, none of robot"
            f" {robot}: `secrets init --robots {','.join([*fleet, robot])}` on the CA's machine"
        )
    return ""


def require_fleet(secrets: str | Path, robots: list[str]) -> None:
    """Several robots on split profiles need a split fleet's folder (`secrets init --robots`)."""
    if len(robots) > 1 and not fleet_of(secrets):
        raise ConfigError(
            f"robots {', '.join(robots)}: {secrets} holds no split fleet's certificates"
            f" (`python -m services.launch.secrets init --robots {','.join(robots)}`)"
        )
