"""Names of a launch: a recording name no other launch uses, the secrets folder.

Kept free of heavy imports (the launcher imports this; certificates are issued elsewhere)."""

from __future__ import annotations

import itertools
import os
import time
from pathlib import Path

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
