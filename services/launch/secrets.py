"""The split deployment's secrets: a small CA and a certificate + key per router and per user.

    python -m services.launch.secrets init [--robot-address 10.0.0.5 ...] [--offboard-address ...]
    python -m services.launch.secrets init --robots r1,r2 --robot-address r1=10.0.0.5 ...
    python -m services.launch.secrets rotate navigator     # a new key + certificate for one user
    python -m services.launch.secrets files robot          # what to copy to the robot laptop
    python -m services.launch.secrets configs              # rewrite the generated configs

Every file is written 0600 into `deploy/secrets/` (git-ignored; `--dir` or $KINBOT_SECRETS for
another folder). A certificate's common name is its owner's identity on the routers: `robot` and
`offboard` for the two routers, the node's name for each service of the split profiles, and
`operator` for people and their tools. The routers' certificates name the addresses they are
reached at (subject alternative names), checked by whoever connects: `localhost` and 127.0.0.1
always, plus the `--robot-address` / `--offboard-address` values (DNS names or IPs). `init`
keeps what exists (run it again with `--force` to start over: a new CA, every file reissued);
reissue only the routers' certificates for new addresses with `init --reissue-routers`.
A split fleet (`init --robots r1,r2,r3`): each robot laptop's router and users get certificates
of their robot (`robot@r1`, `sim@r1`, ...; `--robot-address r1=HOST`, default
kinbot-r1.local), the offboard PC's per-robot nodes one per robot (`navigator@r1`);
`files robot --robot r1` lists one laptop's.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from common.errors import ConfigError
from common.fleet import parse_robots
from common.paths import ROOT
from services.launch.certs import (
    DEFAULT_DIR,
    DEFAULT_ROBOT_ADDRESS,
    ROUTERS,
    Files,
    fleet_of,
    init,
    machine_files,
    rotate,
    secrets_dir,
)
from services.launch.zconfig import write_configs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m services.launch.secrets",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--dir", help=f"the secrets folder (default $KINBOT_SECRETS or {DEFAULT_DIR})")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("init", help="create the CA and every missing certificate")
    p.add_argument(
        "--robot-address",
        action="append",
        metavar="HOST_OR_IP",
        help="a name or IP the robot router is reached at (repeat; default: the ones its"
        f" certificate names, else {DEFAULT_ROBOT_ADDRESS})",
    )
    p.add_argument("--offboard-address", action="append", metavar="HOST_OR_IP")
    p.add_argument("--force", action="store_true", help="a new CA and every file reissued")
    p.add_argument("--reissue-routers", action="store_true", help="new addresses, same CA")
    p.add_argument("--robots", help="a split fleet: r1,r2,r3 (or a count), one robot router each")
    p = sub.add_parser("rotate", help="a new key and certificate for one user")
    p.add_argument("name")
    sub.add_parser("configs", help="(re)write the router and client configs of the folder")
    p = sub.add_parser("files", help="the files one machine needs, one a line")
    p.add_argument("side", choices=ROUTERS)
    p.add_argument("--robot", help="a split fleet's robot laptop: which robot's")
    args = ap.parse_args(argv)
    root = secrets_dir(args.dir)
    try:
        return run(args, root)
    except ConfigError as e:
        print(f"secrets: {e}", file=sys.stderr)
        return 2


def every_config(root: Path) -> list[Path]:
    """The generated configs of the folder: a split fleet's for each of its robots."""
    return [p for r in fleet_of(root) or ["r1"] for p in write_configs(root, r)]


def run(args: argparse.Namespace, root: Path) -> int:
    if args.command == "init":
        robots = parse_robots(args.robots) if args.robots else None
        issued = init(
            root,
            args.robot_address,
            args.offboard_address,
            args.force,
            args.reissue_routers,
            robots,
        )
        if issued:
            print(f"secrets: issued {', '.join(issued)} in {root}")
        elif not Files(root).ca_key.exists():
            print(f"secrets: {root} holds copied files without the CA key: nothing issued")
        # the generated configs follow the graph and the certificates: written every time
        every_config(root)
    elif args.command == "configs":
        for path in dict.fromkeys(every_config(root)):
            print(path)
    elif args.command == "rotate":
        rotate(root, args.name)
        every_config(root)
        print(f"secrets: new key and certificate for {args.name} in {root}")
    else:
        for path in machine_files(root, args.side, args.robot):
            # relative to the checkout when inside it: `tar` from the root, untar at the root
            path = path.resolve()
            print(path.relative_to(ROOT) if ROOT in path.parents else path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
