"""The split routers' and their users' zenoh configs, generated from the committed templates,
the certificates of a secrets folder and the ACL of the process graph.

    write_configs(root, robot="r1", site="lab")   # <root>/robot.json5, offboard.json5, clients/

`deploy/zenoh/robot.json5` and `offboard.json5` hold what people edit (endpoints, scouting, TLS
options); this adds each router's certificate, key, CA and the `access_control` section that
`services.launch.acl` derives from deploy/graph.yaml. `deploy/zenoh/split-client.json5` is the
template of every service's client config; each user's copy names its own certificate and key.
The generated files are written 0600 next to the certificates and rewritten at every router
start, so they follow the graph; they are never committed.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import zenoh

from common.bus import DEPLOY_ZENOH
from common.errors import ConfigError
from services.launch import acl
from services.launch.certs import (
    ROUTERS,
    Files,
    fleet_of,
    fleet_users,
    of_robot,
    robot_router,
    side_users,
    write_private,
)

CLIENT_TEMPLATE = DEPLOY_ZENOH / "split-client.json5"


def _path(p: Path) -> str:
    # absolute: a service may run from any folder; each machine writes its own copies
    return str(p.resolve())


def tls_section(root: Path, name: str, listens: bool) -> dict[str, Any]:
    files = Files(root)
    out = {
        "root_ca_certificate": _path(files.ca_cert),
        "connect_certificate": _path(files.cert(name)),
        "connect_private_key": _path(files.key(name)),
    }
    if listens:
        out["listen_certificate"] = out["connect_certificate"]
        out["listen_private_key"] = out["connect_private_key"]
    return out


def router_acl(
    side: str,
    robot: str = "r1",
    site: str = "lab",
    robots: list[str] | None = None,
    fleet: bool = False,
) -> dict[str, Any]:
    """The ACL of one machine's router: its users, and the other router as the link; `robots`:
    a fleet's (default: `robot` alone). `fleet`: a split fleet's, where each robot laptop's
    router and users are `<name>@<robot>` (robot side: `robot`'s only) and the offboard router
    links to each robot's router, each link holding its robot's keys only."""
    values = {"robot": robot, "site": site}
    other = next(s for s in ROUTERS if s != side)
    if not fleet:
        users = acl.users_rights(side_users(side), values, robots)
        others = acl.users_rights(side_users(other), values, robots)
        return acl.access_control(users, other, acl.link_rights(users.values(), others.values()))
    if side == "robot":
        mine = acl.users_rights(side_users(side), values)
        users = {of_robot(u, robot): r for u, r in mine.items()}
        offboard = acl.users_rights(side_users(other), values)
        return acl.access_control(users, other, acl.link_rights(mine.values(), offboard.values()))
    fleet_robots = robots or [robot]
    users = acl.users_rights(side_users(side), {**values, "robot": fleet_robots[0]}, fleet_robots)
    links = {}
    for r in fleet_robots:
        each = {**values, "robot": r}
        here = acl.users_rights(side_users(side), each)
        there = acl.users_rights(side_users(other), each)
        links[of_robot(other, r)] = acl.link_rights(here.values(), there.values())
    return acl.access_control(users, None, None, links)


def _with(template: Path, sections: dict[str, Any]) -> zenoh.Config:
    conf = zenoh.Config.from_file(str(template))
    for key, value in sections.items():
        conf.insert_json5(key, json.dumps(value))
    return conf


def router_config(
    root: Path,
    side: str,
    robot: str = "r1",
    site: str = "lab",
    robots: list[str] | None = None,
) -> zenoh.Config:
    fleet = bool(fleet_of(root))
    name = robot_router(root, robot) if side == "robot" else side
    if fleet and side == "robot" and name == side:
        raise ConfigError(
            f"{root} holds a split fleet's certificates ({', '.join(fleet_of(root))}) but none"
            f" of robot {robot}'s: run `secrets init --robots ...,{robot}` on the CA's machine"
        )
    tls = tls_section(root, name, listens=True)
    return _with(
        DEPLOY_ZENOH / f"{side}.json5",
        {
            **{f"transport/link/tls/{k}": v for k, v in tls.items()},
            "access_control": router_acl(side, robot, site, robots, fleet),
        },
    )


def client_config(root: Path, user: str) -> zenoh.Config:
    tls = tls_section(root, user, listens=False)
    return _with(CLIENT_TEMPLATE, {f"transport/link/tls/{k}": v for k, v in tls.items()})


def router_path(root: Path, name: str) -> Path:
    """A router's generated config: `robot.json5`, `offboard.json5`, `robot@r1.json5`."""
    return root / f"{name}.json5"


def client_path(root: Path, user: str) -> Path:
    return root / "clients" / f"{user}.json5"


def _save(path: Path, conf: zenoh.Config, what: str) -> None:
    head = f"// generated by services.launch.zconfig ({what}); rewritten at every router start\n"
    write_private(path, (head + json.dumps(json.loads(str(conf)), indent=1) + "\n").encode())


def write_configs(
    root: Path,
    robot: str = "r1",
    site: str = "lab",
    sides: tuple[str, ...] = ROUTERS,
    robots: list[str] | None = None,
) -> list[Path]:
    """Write the router configs of `sides` and the client configs of their users whose
    certificates are in `root` (a machine holds only its own); returns the files written. A
    split fleet's folder (`robot@<robot>.pem`): the robot router's config is `robot`'s, the
    offboard router's links to every robot of `robots` (default: the folder's)."""
    files = Files(root)
    fleet = fleet_of(root)
    out = []
    for side in sides:
        name = robot_router(root, robot) if side == "robot" else side
        if files.cert(name).exists():
            conf = router_config(root, side, robot, site, robots or fleet or None)
            _save(router_path(root, name), conf, name)
            out.append(router_path(root, name))
        # a robot laptop's router writes its own robot's (another may share the folder)
        of = [robot] if side == "robot" else fleet
        users = fleet_users(side, of) if fleet else side_users(side)
        for user in users:
            if files.cert(user).exists():
                _save(client_path(root, user), client_config(root, user), user)
                out.append(client_path(root, user))
    return out
