"""One machine's router of the split deployment, with its generated config.

    python -m services.launch.router robot|offboard [--secrets DIR] [--robot r1] [--site lab]
        [--listen ENDPOINT ...] [--connect ENDPOINT ...] [--cfg KEY:VALUE ...]

Writes the router's config (template deploy/zenoh/<side>.json5 + its certificate + the ACL
generated from deploy/graph.yaml for `--robot` and `--site`) and the client configs of the
machine's users into the secrets folder, then runs `common.router` on it; `--listen` and
`--connect` replace the template's endpoints (another address for the link, free test ports).
"""

from __future__ import annotations

import argparse
import sys

from common import router
from services.launch.certs import ROUTERS, Files, secrets_dir
from services.launch.zconfig import router_path, write_configs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m services.launch.router", description=__doc__)
    ap.add_argument("side", choices=ROUTERS)
    ap.add_argument(
        "--secrets", help="the secrets folder (default $KINBOT_SECRETS or deploy/secrets)"
    )
    ap.add_argument("--robot", default="r1")
    ap.add_argument("--site", default="lab")
    args, rest = ap.parse_known_args(argv)
    root = secrets_dir(args.secrets)
    files = Files(root)
    if not (files.ca_cert.exists() and files.cert(args.side).exists()):
        print(
            f"router: no {args.side} certificate in {root}: run"
            " `python -m services.launch.secrets init` (see deploy/README.md)",
            file=sys.stderr,
        )
        return 2
    write_configs(root, args.robot, args.site, sides=(args.side,))
    return router.main(["--config", str(router_path(root, args.side)), *rest])


if __name__ == "__main__":
    sys.exit(main())
