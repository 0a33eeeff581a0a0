"""The console in a real browser (Debian's chromium through Playwright, as a tablet: touch,
no mouse) against a whole simulated stack: the page shows the robot and its path live, a tap
on the map sends a goal the robot drives to, and Stop holds the robot until Resume."""

from __future__ import annotations

import shutil
from typing import Any

import pytest

from common.router import free_port
from common.waiting import wait_until
from evaluation.demo.mission import MissionSpec, stack_for
from services.sim.frames import Rigid2D

pytestmark = pytest.mark.slow

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def canvas_point(frame: dict[str, Any], size: tuple[int, int], x: float, y: float) -> tuple:
    """Where the page draws map point (x, y) m on its canvas of `size` px (as console.js)."""
    w, h = size
    res = frame["resolution_m"]
    s = min(w / (frame["width"] * res), h / (frame["height"] * res))
    return (x - frame["origin"][0]) * s, h - (y - frame["origin"][1]) * s


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium (deploy/setup.sh installs Debian's)")
def test_the_page_shows_the_robot_and_a_tap_on_the_map_drives_it_there(site_map, tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api")
    port = free_port()
    spec = MissionSpec(
        world="worlds/default.yaml", map_dir=site_map, out_dir=tmp_path, console_port=port
    )
    goal_x, goal_y, _ = Rigid2D.world_to_map(site_map).apply(5.0, 0.8)  # a free path
    router = f"tcp/127.0.0.1:{free_port()}"
    log = open(tmp_path / "stack.log", "w")
    stack = stack_for(spec, router, tmp_path / "run.mcap", tmp_path / "state", log)
    states: list[str] = []
    try:
        stack.start()
        stack.wait_ready(300)
        with sync_api.sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True)
            # a tablet in landscape: touch events, no mouse
            tablet = {"viewport": {"width": 1180, "height": 820}, "has_touch": True}
            page = browser.new_page(**tablet, is_mobile=True)
            page.on("dialog", lambda d: d.accept())  # the goal's confirm
            page.goto(f"http://127.0.0.1:{port}/")

            def kinbot() -> dict[str, Any]:
                state = page.evaluate("window.kinbot")
                if not states or states[-1] != state["navState"]:
                    states.append(state["navState"])
                return state

            wait_until(lambda: kinbot()["mapFrame"] is not None and kinbot()["poses"] > 3, 120)
            first = kinbot()["poses"]
            wait_until(lambda: kinbot()["poses"] > first, 60)  # live, without reloading
            box = page.locator("#map").bounding_box()
            assert box is not None
            frame = kinbot()["mapFrame"]
            size = page.evaluate("[map.width, map.height]")
            cx, cy = canvas_point(frame, tuple(size), goal_x, goal_y)
            page.touchscreen.tap(
                box["x"] + cx * box["width"] / size[0], box["y"] + cy * box["height"] / size[1]
            )
            wait_until(lambda: (kinbot()["lastAck"] or {}).get("ok") is not None, 30)
            assert kinbot()["lastAck"]["ok"], kinbot()["lastAck"]
            wait_until(lambda: kinbot()["navState"] == "driving", 120)
            wait_until(lambda: kinbot()["pathPoints"] >= 2, 60)
            # the corridor the obstacle watch checks is drawn while it drives
            wait_until(lambda: kinbot()["corridorDraws"] > 0, 60)
            driving = kinbot()
            page.screenshot(path=str(tmp_path / "console_driving.png"))  # the corridor, for people
            page.tap("#pause")  # Stop: the gateway holds the wheels until Resume
            wait_until(lambda: kinbot()["navState"] == "paused", 60)
            assert "stopped by console" in kinbot()["reason"], kinbot()
            # the page takes the pose at 5 Hz (the graph's input_hz): the one shown when the
            # pause comes may be from before the braking (~0.2 s), so the standing pose is read
            # five poses (a second) later
            n = page.evaluate("window.kinbot.poses")
            wait_until(lambda: page.evaluate("window.kinbot.poses") > n + 5, 60)
            n, x0, y0 = page.evaluate("[window.kinbot.poses, view.pose.x, view.pose.y]")
            # held through the navigator's and the obstacle watch's resumes: still paused,
            # and standing, after many more poses (the localiser publishes at its own rate)
            wait_until(lambda: page.evaluate("window.kinbot.poses") > n + 20, 60)
            assert kinbot()["navState"] == "paused", states
            x1, y1 = page.evaluate("[view.pose.x, view.pose.y]")
            assert abs(x1 - x0) + abs(y1 - y0) < 0.05, (x0, y0, x1, y1)
            page.tap("#resume")
            wait_until(lambda: kinbot()["navState"] in ("driving", "turning", "arrived"), 60)
            wait_until(lambda: kinbot()["navState"] in ("arrived", "failed"), 240)
            end = kinbot()
            shot = tmp_path / "console.png"  # the README's picture of the console
            page.screenshot(path=str(shot))
            print(f"console screenshot: {shot}")
            assert page.evaluate("document.documentElement.scrollWidth <= innerWidth")
            page.tap("#localise")  # confirmed by the dialog handler
            wait_until(lambda: kinbot()["poseMode"] == "global", 60)
            browser.close()
        assert end["navState"] == "arrived", (end["reason"], states, end)
        assert "paused" in states, states
        assert end["trackPoints"] >= 10, end  # the driven track was drawn as it drove
        assert "driving" in states, states
        # drawn, and a polygon of 4 vertices a box (none once at the path's end)
        assert driving["corridorDraws"] > 0 and driving["corridorVertices"] % 4 == 0, driving
    finally:
        stack.close()
        log.close()
