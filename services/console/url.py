"""`python -m services.console.url`: prints where the console of deploy/params.yaml serves."""

from __future__ import annotations

import sys

from common import config

from .main import ConsoleConfig


def main() -> int:
    cfg = config.load(ConsoleConfig, "console", None, {})
    print(f"console: http://{cfg.host}:{cfg.port}/ (once the stack is up)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
