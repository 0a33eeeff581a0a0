"""`python -m services.warm`: compile every numba function into its on-disk cache, so that no
service compiles at start (`make setup` runs it).

numba keeps a compiled function next to its source (`__pycache__/<module>.<function>-*.nbi`
and `.nbc`) and recompiles when the source file's modification time or size changes. The
stamp (`.venv/.kinbot-numba` by default) records those of every compiled module together with
the numba and Python versions, so a second run with nothing changed imports no numba at all
(about 0.5 s, the interpreter's start). A stale or missing cache still works: the service compiles at start,
only slower.

    python -m services.warm [--force] [--stamp FILE]
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import importlib.metadata
import sys
import time
from collections.abc import Callable
from pathlib import Path

from common.paths import ROOT

STAMP = ROOT / ".venv" / ".kinbot-numba"

# every module with @njit(cache=True), and the call that compiles all of it for the types the
# services pass (read-only navigable layers, float32 and float64 points)
MODULES = [
    "services.planner.astar",
    "services.planner.lineofsight",
    "services.planner.gradient",
    "services.planner.anyangle",
    "services.obstacle_watch.corridor",
    "services.obstacle_watch.points",
]


def _planner() -> None:
    from services.planner import warm_up

    warm_up()


def _theta_star() -> None:  # the benchmark's yardstick, not called by warm_up()
    import numpy as np

    from services.planner.anyangle import theta_star

    nav = np.ones((3, 3), np.bool_)
    nav.setflags(write=False)
    theta_star(nav, 0, 0, 2, 2)


def _obstacle_watch() -> None:
    from services.obstacle_watch.main import warm_up

    warm_up()


WARM_UPS: list[tuple[str, Callable[[], None]]] = [
    ("planner", _planner),
    ("theta*", _theta_star),
    ("obstacle watch", _obstacle_watch),
]


def source(module: str) -> Path:
    return ROOT / (module.replace(".", "/") + ".py")


def cached(module: str) -> bool:
    """numba has an index file for at least one function of `module` next to its source."""
    src = source(module)
    return any((src.parent / "__pycache__").glob(f"{src.stem}.*.nbi"))


def fingerprint() -> str:
    """What numba's cache depends on: each source's mtime and size, numba's and Python's
    versions (numba is not imported for this)."""
    h = hashlib.sha256()
    h.update(f"numba {importlib.metadata.version('numba')} python {sys.version}\n".encode())
    for m in MODULES:
        st = source(m).stat()
        h.update(f"{m} {st.st_mtime_ns} {st.st_size}\n".encode())
    return h.hexdigest()[:16]


def up_to_date(stamp: Path) -> bool:
    try:
        have = stamp.read_text().strip()
    except OSError:
        return False
    return have == fingerprint() and all(cached(m) for m in MODULES)


def warm(log: Callable[[str], None] = print) -> float:
    """Import every compiled module and run its warm-up; returns the seconds it took."""
    t0 = time.perf_counter()
    for m in MODULES:
        importlib.import_module(m)
    for name, fn in WARM_UPS:
        t = time.perf_counter()
        fn()
        log(f"warm: {name} compiled or loaded in {time.perf_counter() - t:.1f} s")
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m services.warm", description=__doc__.split("\n")[0])
    p.add_argument("--force", action="store_true", help="run the warm-up even if the stamp matches")
    p.add_argument("--stamp", type=Path, default=STAMP, help=f"stamp file (default {STAMP})")
    args = p.parse_args(argv)
    if not args.force and up_to_date(args.stamp):
        return 0
    took = warm()
    missing = [m for m in MODULES if not cached(m)]
    if missing:  # e.g. a read-only tree: numba caches elsewhere or not at all; still works
        print(f"warm: no numba cache next to {', '.join(missing)}; not stamping", file=sys.stderr)
        return 0
    args.stamp.parent.mkdir(parents=True, exist_ok=True)
    args.stamp.write_text(fingerprint() + "\n")
    print(f"warm: numba caches ready ({took:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
