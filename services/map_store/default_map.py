"""The map of a simulated world, built from a fresh raw scan unless it is up to date.

    python -m services.map_store.default_map [--world default] [--map maps/default] [--points 3000000]

`make map`, `make up` and `make demo` build `maps/default` this way: a raw scan of the world by the
simulator (`services.sim raw-scan`), then the map pipeline (`services.map_store build`). The folder
is stamped with the world file's hash and the scan size, so an unchanged world is not rebuilt.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

from common.paths import ROOT
from services.map_store.mapfolder import sha256_file


def ensure_map(
    map_dir: Path,
    say: Callable[[str], None],
    world: str = "default",
    raw_scan_points: int = 3_000_000,
    seed: int = 0,
) -> Path:
    """The map folder of `worlds/<world>.yaml` at `map_dir`, (re)built when out of date."""
    world_file = ROOT / "worlds" / f"{world}.yaml"
    scan = map_dir.parent / f"{map_dir.name}.scan.ply"
    stamp = map_dir / "world.sha256"
    want = f"{sha256_file(world_file)} {raw_scan_points}"
    if (map_dir / "meta.json").exists() and stamp.exists() and stamp.read_text() == want:
        say(f"map {map_dir} is up to date")
        return map_dir
    map_dir.parent.mkdir(parents=True, exist_ok=True)
    say(f"raw scan of {world} ({raw_scan_points} points) -> {scan}")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "services.sim",
            "raw-scan",
            world,
            "--points",
            str(raw_scan_points),
            "--out",
            str(scan),
            "--seed",
            str(seed),
        ],
        check=True,
    )
    say(f"map pipeline {scan} -> {map_dir}")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "services.map_store",
            "build",
            str(scan),
            "--out",
            str(map_dir),
            "--force",
        ],
        check=True,
    )
    stamp.write_text(want)
    return map_dir


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m services.map_store.default_map",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--world", default="default")
    ap.add_argument("--map", type=Path, default=ROOT / "maps" / "default")
    ap.add_argument("--points", type=int, default=3_000_000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    ensure_map(args.map, print, args.world, args.points, args.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
