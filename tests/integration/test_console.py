"""The console in a real browser (Debian's chromium through Playwright) against a whole
simulated stack: the page shows the robot and its path live, and a click on the map sends a
goal the robot drives to."""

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
def test_the_page_shows_the_robot_and_a_click_on_the_map_drives_it_there(site_map, tmp_path):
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
            page = browser.new_page(viewport={"width": 1400, "height": 800})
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
            page.mouse.click(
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
            wait_until(lambda: kinbot()["navState"] in ("arrived", "failed"), 240)
            end = kinbot()
            shot = tmp_path / "console.png"  # the README's picture of the console
            page.screenshot(path=str(shot))
            print(f"console screenshot: {shot}")
            page.click("#pause")  # the stop button: a pause the gateway takes
            wait_until(lambda: (kinbot()["lastAck"] or {}).get("done") == "pause", 30)
            page.click("#localise")  # confirmed by the dialog handler
            wait_until(lambda: kinbot()["poseMode"] == "global", 60)
            browser.close()
        assert end["navState"] == "arrived", (end["reason"], states, end)
        assert end["trackPoints"] >= 10, end  # the driven track was drawn as it drove
        assert "driving" in states, states
        # drawn, and a polygon of 4 vertices a box (none once at the path's end)
        assert driving["corridorDraws"] > 0 and driving["corridorVertices"] % 4 == 0, driving
    finally:
        stack.close()
        log.close()
