"""The floor band on a floor the calibration does not describe exactly: tilted 1 deg and
raised 2 cm, seen through Kinect-like depth noise (sigma 1.5 mm x z^2)."""

from __future__ import annotations

import math

import pytest

from evaluation.synthetic.depth_scene import box_frame
from services.obstacle_watch.watch import ObstacleWatch, WatchParams

TILT = math.tan(math.radians(1.0))
RAISE_M = 0.02
NOISE = 0.0015
FLOORS = {
    "rising ahead": (TILT, 0.0, RAISE_M),
    "rising left": (0.0, TILT, RAISE_M),
    "rising right": (0.0, -TILT, RAISE_M),
}


def watch_along(heading_deg: float, params: WatchParams | None = None) -> ObstacleWatch:
    """A watch on a 4 m straight path from the robot at the origin, aimed `heading_deg`."""
    h = math.radians(heading_deg)
    w = ObstacleWatch(params or WatchParams())
    w.on_path(
        {"status": "OK", "goal_id": "g", "waypoints": [[0, 0], [4 * math.cos(h), 4 * math.sin(h)]]}
    )
    w.on_pose({"x": 0.0, "y": 0.0, "theta": 0.0})
    w.on_motor({"state": "moving"})
    return w


def frames(plane, boxes=(), n: int = 4, pitch_rad: float = 0.0):
    for i in range(n):
        yield box_frame(
            list(boxes),
            pitch_rad=pitch_rad,
            floor_plane=plane,
            noise_per_m2=NOISE,
            seed=i,
            stamp_ns=i + 1,
        )


@pytest.mark.parametrize("floor", FLOORS)
@pytest.mark.parametrize("heading_deg", [0.0, 20.0, 25.0, -22.0])
def test_bare_floor_off_the_calibration_never_blocks_out_to_4_m(floor, heading_deg):
    w = watch_along(heading_deg)
    for i, frame in enumerate(frames(FLOORS[floor])):
        step = w.on_frame(frame, 0.05 * i)
        assert step.hit is not None and not step.hit.blocked, (step.hit.distance_m, step.hit.points)
        assert not step.pause and step.event["state"] == "clear"
    assert w.floor_fit is not None and w.floor_fit.ok
    a, b, c = w.floor
    assert c == pytest.approx(RAISE_M, abs=0.005)
    assert (a, b) == pytest.approx(FLOORS[floor][:2], abs=0.002)


def test_the_fixed_3_cm_band_on_the_calibrated_floor_would_stop_there():
    fixed = WatchParams(floor_margin_m=0.03, floor_noise_per_m2=0.0, floor_refit=False)
    w = watch_along(0.0, fixed)
    step = w.on_frame(next(frames(FLOORS["rising ahead"])), 0.0)
    assert step.hit is not None and step.hit.blocked and step.hit.distance_m < 4.0


@pytest.mark.parametrize("floor", ["rising ahead", "rising left"])
def test_a_5_cm_box_at_3_m_on_that_floor_is_still_found(floor):
    a, _b, c = FLOORS[floor]
    z0 = a * 3.0 + c  # the box stands on the real floor
    box = ((3.0, -0.15, z0), (3.3, 0.15, z0 + 0.05))
    w = watch_along(0.0)
    for i, frame in enumerate(frames(FLOORS[floor], [box], n=3)):
        step = w.on_frame(frame, 0.05 * i)
        assert step.hit is not None and step.hit.blocked
    assert step.event["blocked"] and step.event["state"] == "blocked"
    assert step.event["distance_m"] == pytest.approx(3.0, abs=0.05)
    assert not step.pause  # far: reported, not stopped for


def test_with_no_floor_in_view_the_calibration_is_kept():
    w = watch_along(0.0)
    wall = ((0.7, -3.0, 0.0), (0.9, 3.0, 2.0))  # fills the view
    step = w.on_frame(box_frame([wall], floor=False), 0.0)
    assert w.floor_fit is not None and not w.floor_fit.ok
    assert w.floor == (0.0, 0.0, 0.0)
    assert step.event["blocked"] and step.pause  # 0.7 m: stopped for on the first frame


def test_the_floor_is_refitted_once_a_period_and_on_every_blocked_frame():
    """30 Hz frames: a flat floor is fitted on the first frame and then every 0.2 s; a bump
    that tilts the floor 1 deg and lifts it 2 cm between two fits is fitted on the frame that
    would be blocked by it, so it is never reported, and the robot never stopped for it."""
    w = watch_along(0.0)
    period_ns = round(WatchParams().floor_refit_period_s * 1e9)
    stamp = 1
    for i in range(30):  # one second of a flat floor
        frame = box_frame([], floor_plane=(0.0, 0.0, 0.0), noise_per_m2=NOISE, seed=i)
        frame["stamp_ns"] = stamp = 1 + i * 33_333_333
        step = w.on_frame(frame, i / 30)
        assert step.event["state"] == "clear"
    assert w.floor_fits == 1 + 29 * 33_333_333 // period_ns
    fits = w.floor_fits
    bump = box_frame([], floor_plane=FLOORS["rising ahead"], noise_per_m2=NOISE, seed=99)
    bump["stamp_ns"] = stamp + 33_333_333  # not yet a period since the last fit
    step = w.on_frame(bump, 1.0)
    assert w.floor_fits == fits + 1
    assert step.hit is not None and not step.hit.blocked and not step.pause
    assert step.event["state"] == "clear"
    assert w.floor[2] == pytest.approx(RAISE_M, abs=0.005)


def test_a_box_is_still_stopped_for_on_its_first_frame_between_two_fits():
    w = watch_along(0.0)
    for i in range(3):
        frame = box_frame([], noise_per_m2=NOISE, seed=i, stamp_ns=1 + i * 33_333_333)
        w.on_frame(frame, i / 30)
    box = ((0.6, -0.15, 0.0), (0.9, 0.15, 0.05))  # 5 cm tall, in the stop zone
    frame = box_frame([box], noise_per_m2=NOISE, seed=7, stamp_ns=1 + 3 * 33_333_333)
    step = w.on_frame(frame, 0.1)
    assert step.event["blocked"] and step.pause
    assert step.event["distance_m"] == pytest.approx(0.6, abs=0.03)
