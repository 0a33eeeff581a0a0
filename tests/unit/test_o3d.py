"""Open3D is imported without its plotly viewer (dash and plotly cost every process that
imports Open3D 0.3-0.5 s of start-up)."""

from __future__ import annotations

import subprocess
import sys

from common.paths import ROOT

PROBE = """
import sys
from common.o3d import o3d
scene = o3d.t.geometry.RaycastingScene()  # what the simulator uses works
assert "dash" not in sys.modules and "plotly" not in sys.modules, "viewer imported"
try:
    o3d.visualization.draw_plotly([])
except RuntimeError as e:
    print("refused:", e)
"""


def test_open3d_comes_without_dash_and_its_viewer_says_why_it_is_missing():
    out = subprocess.run(
        [sys.executable, "-c", PROBE], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert "refused: Open3D's plotly viewer is not loaded" in out.stdout
