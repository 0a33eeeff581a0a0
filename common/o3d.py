"""Open3D without its plotly viewer: `from common.o3d import o3d`.

`import open3d` imports `open3d.visualization.draw_plotly`, which imports dash and plotly
(0.3-0.5 s and ~30 MB in every process) whether or not anything is drawn. kinbot never draws
with it, so a stand-in module takes its place; calling it says why it is not there.
"""

from __future__ import annotations

import sys
import types

VIEWER = "open3d.visualization.draw_plotly"


def _stand_in() -> types.ModuleType:
    mod = types.ModuleType(VIEWER)

    def not_loaded(*_args: object, **_kw: object) -> None:
        raise RuntimeError("Open3D's plotly viewer is not loaded in kinbot (common/o3d.py)")

    for name in ("get_plotly_fig", "draw_plotly", "draw_plotly_server"):
        setattr(mod, name, not_loaded)
    return mod


if "open3d" not in sys.modules:
    sys.modules.setdefault(VIEWER, _stand_in())

import open3d as o3d  # noqa: E402

__all__ = ["o3d"]
