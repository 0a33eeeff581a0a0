"""CPU and memory of a running stack, per process (psutil), for benches and tests.

    nodes = find_nodes(ROOT, parent=launcher_pid)      # {"recorder": psutil.Process, ...}
    cpu = cpu_percent(nodes, duration_s=20.0)          # {"recorder": 4.1, ...} % of one core
    mem = memory_mb(nodes)                             # {"recorder": Memory(pss, rss, uss)}

A node is a Python process whose working folder is the repository and whose command line runs
`-m <module>`; it is named after its module (`services.recorder` -> `recorder`,
`common.router` -> `router`). Other people's stacks on the same machine run from other folders
and are left out. A process's children (none today) are counted with it.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import NamedTuple

import psutil

MB = 1024 * 1024


def node_name(cmdline: list[str]) -> str | None:
    """`recorder` of [python, -m, services.recorder, record, ...]; None without `-m`."""
    if "-m" not in cmdline[:-1]:
        return None
    module = cmdline[cmdline.index("-m") + 1]
    return module.removesuffix(".__main__").rsplit(".", 1)[-1]


def find_nodes(root: Path, parent: int | None = None) -> dict[str, psutil.Process]:
    """The stack's processes run from `root` (children of `parent` only, if given), by name."""
    out: dict[str, psutil.Process] = {}
    root = Path(root).resolve()
    for p in psutil.process_iter(["cmdline", "cwd", "ppid"]):
        info = p.info
        if parent is not None and info["ppid"] != parent:
            continue
        if not info["cwd"] or Path(info["cwd"]).resolve() != root:
            continue
        name = node_name(info["cmdline"] or [])
        if name is not None and name != "launch":
            out[name] = p
    return out


def _tree(p: psutil.Process) -> list[psutil.Process]:
    try:
        return [p, *p.children(recursive=True)]
    except psutil.Error:
        return [p]


def cpu_s(p: psutil.Process) -> float:
    """CPU seconds (user + system) `p` and its children used since they started."""
    total = 0.0
    for q in _tree(p):
        try:
            t = q.cpu_times()
        except psutil.Error:
            continue
        total += t.user + t.system
    return total


def cpu_percent(nodes: dict[str, psutil.Process], duration_s: float) -> dict[str, float]:
    """CPU time of each node over the next `duration_s`, as % of one core."""
    before = {n: cpu_s(p) for n, p in nodes.items()}
    t0 = time.monotonic()
    time.sleep(duration_s)
    wall = time.monotonic() - t0
    return {n: 100.0 * (cpu_s(p) - before[n]) / wall for n, p in nodes.items()}


class Memory(NamedTuple):
    """One node's memory in MB. PSS shares each mapped page among the processes that map it;
    USS is what the node alone holds (its heap, its copies). The libraries' share in PSS
    follows the page cache: just-installed files are mapped more fully (fault-around)."""

    pss: float
    rss: float
    uss: float


def memory_mb(nodes: dict[str, psutil.Process]) -> dict[str, Memory]:
    """The memory of each node and its children."""
    out = {}
    for n, p in nodes.items():
        pss = rss = uss = 0.0
        for q in _tree(p):
            try:
                m = q.memory_full_info()
            except psutil.Error:
                continue
            pss += getattr(m, "pss", m.rss) / MB
            rss += m.rss / MB
            uss += m.uss / MB
        out[n] = Memory(pss, rss, uss)
    return out


def table(
    cpu_still: dict[str, float], cpu_driving: dict[str, float], mem: dict[str, Memory]
) -> str:
    """One line per node: CPU % standing, CPU % driving, PSS, USS and RSS MB."""
    head = f"  {'process':<16} {'cpu still %':>11} {'cpu drive %':>11}"
    lines = [head + f" {'PSS MB':>8} {'USS MB':>8} {'RSS MB':>8}"]
    for n in sorted(mem, key=lambda n: -mem[n].pss):
        m = mem[n]
        still, drive = cpu_still.get(n, float("nan")), cpu_driving.get(n, float("nan"))
        row = f"  {n:<16} {still:>11.1f} {drive:>11.1f}"
        lines.append(row + f" {m.pss:>8.0f} {m.uss:>8.0f} {m.rss:>8.0f}")
    return "\n".join(lines)
