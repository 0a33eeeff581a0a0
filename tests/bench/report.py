"""Benchmark figures: printed as a table and merged into `.bench/results.json`.

Every figure is stored as name -> {value, unit, reference}, where `reference` is the figure it is
compared with (a thesis number, a target, or a baseline measured in the same run).
"""

from __future__ import annotations

import json
import os

from common.paths import ROOT

RESULTS = ROOT / ".bench" / "results.json"


def record(name: str, value: float, unit: str, reference: str) -> None:
    """Print one figure and merge it into `.bench/results.json` (atomic replace)."""
    print(f"  {name:<48} {value:>12.4g} {unit:<8} ref: {reference}", flush=True)
    RESULTS.parent.mkdir(exist_ok=True)
    data = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    data[name] = {"value": float(value), "unit": unit, "reference": reference}
    tmp = RESULTS.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True))
    os.replace(tmp, RESULTS)


def section(title: str) -> None:
    print(f"\n== {title}", flush=True)
