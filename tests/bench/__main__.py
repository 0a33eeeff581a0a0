"""`make bench`: every tests/bench/bench_*.py in its own process; a table on stdout and the
figures in .bench/results.json. `python -m tests.bench bus planner` runs a subset."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from common.paths import ROOT

HERE = Path(__file__).resolve().parent


def main(argv: list[str]) -> int:
    names = sorted(p.stem for p in HERE.glob("bench_*.py"))
    if argv:
        names = [n for n in names if n.removeprefix("bench_") in argv or n in argv]
    failed = []
    for name in names:
        t0 = time.monotonic()
        print(f"\n#### {name}", flush=True)
        rc = subprocess.call([sys.executable, "-m", f"tests.bench.{name}"], cwd=ROOT)
        print(
            f"#### {name}: {'ok' if rc == 0 else f'FAILED ({rc})'} in {time.monotonic() - t0:.0f} s",
            flush=True,
        )
        if rc:
            failed.append(name)
    print(f"\nfigures in {ROOT / '.bench' / 'results.json'}")
    if failed:
        print(f"failed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
