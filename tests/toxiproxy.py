"""toxiproxy inside a namespace of tests/netns.py, driven through its HTTP API.

    proxy = Toxiproxy(link, "offboard", log)       # .venv/bin/toxiproxy-server (deploy/toxiproxy.sh)
    proxy.wait_ready()
    proxy.add("robot", listen="127.0.0.1:7448", upstream="10.77.0.1:7448")
    proxy.toxic("robot", "latency", "downstream", latency=50)
    ...
    proxy.stop()

The API listens on the namespace's loopback; requests go out from a thread inside that
namespace (Link.run_in), so nothing listens outside it. Toxic attributes are toxiproxy's own
(latency ms, reset_peer timeout ms, ...); `toxicity` is the share of connections a toxic applies
to.
"""

from __future__ import annotations

import json
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

from common.paths import ROOT
from common.waiting import wait_until
from tests.netns import Link
from tests.support import Proc

BIN = ROOT / ".venv" / "bin" / "toxiproxy-server"
API_PORT = 8474
SEED = 16


def unavailable() -> str | None:
    if not BIN.exists():
        return f"no {BIN.relative_to(ROOT)} (deploy/toxiproxy.sh builds it; needs Go)"
    return None


class Toxiproxy:
    def __init__(self, link: Link, role: str, log: Path) -> None:
        self.link, self.role = link, role
        # seeded: which connections a partial toxic hits is the same on every run
        argv = [str(BIN), "-host", "127.0.0.1", "-port", str(API_PORT), "-seed", str(SEED)]
        self.proc = Proc(link.exec(role, argv), log)

    def api(self, method: str, path: str, body: dict[str, Any] | None = None) -> Any:
        """One API request; the decoded JSON answer (None when empty)."""
        data = json.dumps(body).encode() if body is not None else None
        req = urllib.request.Request(f"http://127.0.0.1:{API_PORT}{path}", data=data, method=method)
        req.add_header("Content-Type", "application/json")

        def send() -> Any:
            with urllib.request.urlopen(req, timeout=5) as r:
                text = r.read()
            return json.loads(text) if text.strip() else None

        return self.link.run_in(self.role, send)

    def wait_ready(self, timeout_s: float = 30.0) -> None:
        def up() -> bool:
            try:
                self.api("GET", "/version")
                return True
            except (OSError, urllib.error.URLError):
                return self.proc.p.poll() is not None  # an exited proxy answers no more

        assert wait_until(up, timeout_s) and self.proc.p.poll() is None, self.proc.output()

    def add(self, name: str, listen: str, upstream: str) -> None:
        self.api("POST", "/proxies", {"name": name, "listen": listen, "upstream": upstream})

    def toxic(
        self, proxy: str, kind: str, stream: str, toxicity: float = 1.0, **attrs: Any
    ) -> None:
        body = {
            "name": f"{kind}_{stream}",
            "type": kind,
            "stream": stream,
            "toxicity": toxicity,
            "attributes": attrs,
        }
        self.api("POST", f"/proxies/{proxy}/toxics", body)

    def enable(self, name: str, enabled: bool) -> None:
        """A disabled proxy closes every connection through it (both ends see a reset) and
        accepts none until enabled again."""
        self.api("POST", f"/proxies/{name}", {"enabled": enabled})

    def toxics(self, proxy: str) -> list[dict[str, Any]]:
        return list(self.api("GET", f"/proxies/{proxy}/toxics"))

    def stop(self) -> None:
        self.proc.stop()
