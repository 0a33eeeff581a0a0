"""A service behind the launcher's start gate: its preload runs at once, its bus session and
`run` only once the gate says go; a gate closed without go ends it cleanly, before any session."""

from __future__ import annotations

import os

from tests.support import PY, Proc, bus_args, free_port

SERVICE = """
import dataclasses, sys
from common import service

@dataclasses.dataclass
class Cfg:
    pass

def run(cfg, ctx):
    print("running", flush=True)
    ctx.ready()
    ctx.wait()

sys.exit(service.main("gate_probe", Cfg, run, sys.argv[1:], preload=lambda: print("preloaded")))
"""


def _gated(tmp_path, endpoint: str, name: str) -> tuple[Proc, int]:
    read, write = os.pipe()
    p = Proc(
        [PY, "-c", SERVICE, *bus_args(endpoint)],
        tmp_path / f"{name}.log",
        env={"KINBOT_START_GATE": str(read)},
        pass_fds=(read,),
    )
    os.close(read)
    return p, write


def test_preload_runs_before_the_gate_and_the_service_only_after_it(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = Proc([PY, "-m", "common.router", "--listen", ep], tmp_path / "router.log")
    started, stopped = _gated(tmp_path, ep, "started"), _gated(tmp_path, ep, "stopped")
    try:
        router.wait_for("router listening")
        for p, _ in (started, stopped):
            p.wait_for("preloaded")
            assert "started (robot" not in p.output()  # no bus session behind a closed gate
        os.write(started[1], b"go")
        os.close(started[1])
        started[0].wait_for("running")
        started[0].wait_for('msg="ready"')
        os.close(stopped[1])  # the launcher stopping before this node's start
        assert stopped[0].p.wait(30) == 0
        out = stopped[0].output()
        assert "stopped before its start" in out and "running" not in out, out
    finally:
        for p, _ in (started, stopped):
            p.stop()
        router.stop()
