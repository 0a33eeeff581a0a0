"""One machine's router of the split deployment, with its generated config.

    python -m services.launch.router robot|offboard [--secrets DIR] [--robot r1] [--site lab]
        [--robots r1,r2] [--link r1=tls/HOST:7448,r2=...]
        [--listen ENDPOINT ...] [--connect ENDPOINT ...] [--cfg KEY:VALUE ...]

Writes the router's config (template deploy/zenoh/<side>.json5 + its certificate + the ACL
generated from deploy/graph.yaml for `--robot` and `--site`) and the client configs of the
machine's users into the secrets folder, then runs `common.router` on it; `--listen` and
`--connect` replace the template's endpoints (another address for the link, free test ports).
A split fleet (a folder of `secrets init --robots`): the robot router serves `--robot`'s users
only; the offboard router links to every robot of `--robots`, each at its `--link` endpoint.
"""

from __future__ import annotations

import argparse
import json
import sys

from common import router
from common.errors import ConfigError
from common.fleet import parse_robots
from services.launch.certs import ROUTERS, Files, robot_router, secrets_dir
from services.launch.naming import parse_links, require_fleet, robot_login
from services.launch.zconfig import router_path, write_configs


def robots_arg(text: str) -> list[str]:
    """`r1,r2` or the launcher's JSON list `["r1", "r2"]`."""
    return parse_robots(",".join(json.loads(text)) if text.startswith("[") else text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m services.launch.router", description=__doc__)
    ap.add_argument("side", choices=ROUTERS)
    ap.add_argument(
        "--secrets", help="the secrets folder (default $KINBOT_SECRETS or deploy/secrets)"
    )
    ap.add_argument("--robot", default="r1")
    ap.add_argument("--robots", help="offboard: the fleet (default: --robot alone)")
    ap.add_argument(
        "--link", help="offboard: each robot router's link endpoint (r1=tls/HOST:7448,...)"
    )
    ap.add_argument("--site", default="lab")
    args, rest = ap.parse_known_args(argv)
    root = secrets_dir(args.secrets)
    files = Files(root)
    name = robot_router(root, args.robot) if args.side == "robot" else args.side
    try:
        if args.side == "robot":
            robot_login(root, args.robot)  # a fleet's folder must hold this robot's own
        if not (files.ca_cert.exists() and files.cert(name).exists()):
            raise ConfigError(
                f"no {name} certificate in {root}: run"
                " `python -m services.launch.secrets init` (see deploy/README.md)"
            )
        robots = robots_arg(args.robots) if args.robots else [args.robot]
        if args.side == "offboard":
            require_fleet(root, robots)
        links = parse_links(args.link, robots) if args.link else {}
        write_configs(root, args.robot, args.site, sides=(args.side,), robots=robots)
    except ConfigError as e:
        print(f"router: {e}", file=sys.stderr)
        return 2
    connect = [a for r in robots if r in links for a in ("--connect", links[r])]
    return router.main(["--config", str(router_path(root, name)), *connect, *rest])


if __name__ == "__main__":
    sys.exit(main())
