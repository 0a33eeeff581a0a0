"""Output names of a launch: a recording name no other launch uses."""

from __future__ import annotations

import itertools
import os
import time
from pathlib import Path

from common.recording import recording_parts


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
