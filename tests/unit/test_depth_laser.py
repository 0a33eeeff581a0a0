"""depth_to_scan: the virtual laser of rendered frames against known geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.depth_capture.laser import depth_to_scan
from services.sim.kinect import Intrinsics, Mount, NoiseModel, VirtualKinect
from services.sim.world import build_world, load_world

QUIET = NoiseModel(enabled=False)


def wall_world(d: float, furniture: list | None = None):
    return build_world(
        {
            "floor": {"outline": [[-1, -10], [20, -10], [20, 10], [-1, 10]]},
            "walls": [{"points": [[d + 0.05, -10], [d + 0.05, 10]], "thickness": 0.1}],
            "furniture": furniture or [],
        }
    )


def bearings(scan: dict) -> np.ndarray:
    n = len(scan["ranges_m"])
    return scan["angle_min"] + scan["angle_increment"] * np.arange(n)


def corridor_expected(phi: np.ndarray, x0: float, y0: float) -> np.ndarray:
    """Ranges from (x0, y0) looking +x in the default world's corridor; NaN where the ray
    leaves through a doorway or the wall is beyond the depth range."""
    south, north = 0.075, 1.55
    doors = [(1.55, 2.45), (5.55, 6.45), (9.5, 10.5)]
    out = np.full(phi.shape, np.nan)
    for i, a in enumerate(phi):
        if abs(a) < 1e-6:
            continue
        r = (north - y0) / math.sin(a) if a > 0 else (y0 - south) / math.sin(-a)
        x_hit = x0 + r * math.cos(a)
        if r * math.cos(a) > 5.5:
            continue  # beyond the Kinect's depth range
        if a > 0 and any(lo - 0.05 < x_hit < hi + 0.05 for lo, hi in doors):
            continue
        out[i] = r
    return out


def test_scan_of_a_rendered_corridor_matches_the_wall_distances():
    w = load_world("default")
    frame = VirtualKinect(w, noise=QUIET).render(1.0, 0.8, 0.0)
    scan = depth_to_scan(frame)
    phi = bearings(scan)
    expect = corridor_expected(phi, 1.0, 0.8)
    got = scan["ranges_m"]
    ok = np.isfinite(expect)
    assert ok.sum() > 300
    assert np.isfinite(got[ok]).mean() > 0.99
    # a beam is the nearest return over its bearing bin (one increment wide): on an oblique
    # wall the range changes across the bin by up to the slope times the increment
    inc = scan["angle_increment"]
    slope = np.abs(
        corridor_expected(phi + inc / 2, 1.0, 0.8) - corridor_expected(phi - inc / 2, 1.0, 0.8)
    )
    ok &= np.isfinite(slope)
    assert (np.abs(got[ok] - expect[ok]) <= 0.005 + slope[ok]).all()
    assert scan["ranges_m"].dtype == np.float32
    assert scan["angle_increment"] > 0 and scan["angle_min"] < 0


def test_scan_of_a_noisy_corridor_stays_within_the_noise_model():
    w = load_world("default")
    frame = VirtualKinect(w, seed=5).render(1.0, 0.8, 0.0)
    scan = depth_to_scan(frame)
    expect = corridor_expected(bearings(scan), 1.0, 0.8)
    got = scan["ranges_m"]
    both = np.isfinite(expect) & np.isfinite(got)
    assert both.sum() > 0.5 * np.isfinite(expect).sum()
    nm = NoiseModel()
    tol = 4 * nm.sigma_m(expect[both]) + nm.step_m(expect[both]) + 0.01
    assert (np.abs(got[both] - expect[both]) < tol).mean() > 0.99


def test_flat_wall_angles_and_ranges():
    frame = VirtualKinect(wall_world(2.0), noise=QUIET).render(0.0, 0.0, 0.0)
    scan = depth_to_scan(frame)
    phi = bearings(scan)
    k = Intrinsics.kinect(640)
    half = math.atan((k.width - 1) / 2 / k.fx)
    assert scan["angle_min"] == pytest.approx(-half, abs=1e-4)
    assert phi[-1] == pytest.approx(half, abs=1e-4)
    assert np.isfinite(scan["ranges_m"]).all()
    np.testing.assert_allclose(scan["ranges_m"], 2.0 / np.cos(phi), atol=0.005)
    assert scan["range_min_m"] == 0.5 and scan["range_max_m"] >= 5.5
    far = depth_to_scan(VirtualKinect(wall_world(6.0), noise=QUIET).render(0, 0, 0))
    assert np.isnan(far["ranges_m"]).all()


def test_pitched_and_offset_mount_is_taken_into_account():
    mount = Mount(height_m=0.25, forward_m=0.12, pitch_rad=math.radians(15))
    frame = VirtualKinect(wall_world(2.0), Intrinsics.kinect(320), mount, noise=QUIET).render(
        0.0, 0.0, 0.0
    )
    scan = depth_to_scan(frame, beams=160)
    assert len(scan["ranges_m"]) == 160
    assert scan["origin_forward_m"] == pytest.approx(0.12)
    phi = bearings(scan)
    good = np.isfinite(scan["ranges_m"])
    assert good.mean() > 0.95
    # ranges are from the camera, which is 0.12 m ahead of the rotation centre
    np.testing.assert_allclose(scan["ranges_m"][good], (2.0 - 0.12) / np.cos(phi[good]), atol=0.01)


def test_height_band_sees_only_obstacles_at_sensor_height():
    low = {"type": "box", "center": [1.0, 0.0], "size": [0.2, 3.0, 0.15]}
    tall = {"type": "box", "center": [1.0, 0.0], "size": [0.2, 3.0, 0.30]}
    for box, expect in [(low, 2.0), (tall, 0.9)]:
        frame = VirtualKinect(wall_world(2.0, [box]), noise=QUIET).render(0.0, 0.0, 0.0)
        r = depth_to_scan(frame)["ranges_m"]
        centre = r[len(r) // 2 - 20 : len(r) // 2 + 20]
        np.testing.assert_allclose(centre, expect, atol=0.01)
    # a wide band reaches down to the low box
    frame = VirtualKinect(wall_world(2.0, [low]), noise=QUIET).render(0.0, 0.0, 0.0)
    wide = depth_to_scan(frame, band_m=0.3)["ranges_m"]
    assert abs(float(wide[len(wide) // 2]) - 0.9) < 0.01


def test_noisy_ranges_are_unbiased_and_a_leg_before_a_wall_is_still_the_range():
    """A beam's range is its nearest surface's mean, not its minimum: with the Kinect's noise
    the mean error over a frame stays within a few millimetres where the minimum is short by
    0.5-2.4 cm; a thin leg in front of the wall still gives the leg's range."""
    for d in (1.5, 3.0, 4.5):
        k = VirtualKinect(wall_world(d), Intrinsics.kinect(320), seed=3)
        errs = []
        for i in range(4):
            scan = depth_to_scan(k.render(0.0, 0.0, 0.0, t=float(i)))
            phi = bearings(scan)
            good = np.isfinite(scan["ranges_m"])
            ahead = scan["origin_forward_m"]
            errs.append(scan["ranges_m"][good] - (d - ahead) / np.cos(phi[good]))
        e = np.concatenate(errs)
        sigma = NoiseModel().sigma_m(d)
        assert abs(float(np.mean(e))) < 0.25 * sigma + 0.002, (d, float(np.mean(e)), sigma)
    leg = {"type": "cylinder", "center": [1.5, 0.0], "radius": 0.02, "height": 0.7}
    frame = VirtualKinect(wall_world(3.0, [leg]), Intrinsics.kinect(320), seed=3).render(0, 0, 0)
    scan = depth_to_scan(frame)
    centre = scan["ranges_m"][len(scan["ranges_m"]) // 2 - 1 : len(scan["ranges_m"]) // 2 + 2]
    expect = 1.5 - 0.02 - scan["origin_forward_m"]
    assert np.nanmin(centre) == pytest.approx(expect, abs=0.02), centre


def test_a_beam_without_a_return_still_says_how_far_the_floor_was_seen():
    """A wall beyond the depth range leaves the band empty, but the floor is seen out to where
    grazing incidence loses it; a box standing in the way ends the floor short of it."""
    world = wall_world(8.0)  # beyond the 5.5 m depth range
    frame = VirtualKinect(world, Intrinsics.kinect(320), seed=5).render(0, 0, 0)
    scan = depth_to_scan(frame)
    assert np.isnan(scan["ranges_m"]).all()
    floor = scan["floor_m"]
    assert np.isfinite(floor).mean() > 0.95
    assert 1.2 < float(np.nanmedian(floor)) < 3.0  # the simulator drops the floor at 72-84 deg
    box = {"type": "box", "center": [1.2, 0.0], "size": [0.3, 0.6, 0.15]}  # below the band
    frame = VirtualKinect(wall_world(8.0, [box]), Intrinsics.kinect(320), seed=5).render(0, 0, 0)
    scan = depth_to_scan(frame)
    phi = bearings(scan)
    behind = np.abs(np.tan(phi) * 1.05) < 0.25  # beams that meet the box's near face
    assert np.isnan(scan["ranges_m"][behind]).all()  # too low for the band
    assert np.nanmax(scan["floor_m"][behind]) < 1.05 + 0.07  # the floor ends at the box's foot
    assert np.nanmedian(scan["floor_m"][~behind]) > 1.2
    # the box is below the band but not below the robot's height: an obstacle at its face
    inner = np.abs(np.tan(phi) * 1.05) < 0.2
    assert np.allclose(scan["obstacle_m"][inner], 1.05 / np.cos(phi[inner]), atol=0.03)
    assert np.isnan(scan["obstacle_m"][~behind & (np.abs(phi) > 0.35)]).all()  # floor only


def test_a_low_box_inside_the_blind_range_leaves_its_beams_without_a_floor_range() -> None:
    """A 0.2 m box 0.35 m ahead: nearer than the depth range, under the band, so neither
    sees it; the wall behind is in the band. The floor just past the blind range is hidden
    behind the box, so those beams get no floor range (the mapper then clears nothing along
    them); beams beside the box see the floor as usual."""
    box = {"type": "box", "center": [0.45, 0.0], "size": [0.2, 0.3, 0.2]}
    frame = VirtualKinect(wall_world(1.5, [box]), Intrinsics.kinect(320), seed=4).render(0, 0, 0)
    scan = depth_to_scan(frame)
    phi = bearings(scan)
    behind = np.abs(np.tan(phi) * 0.35) < 0.1
    assert np.isfinite(scan["ranges_m"][behind]).mean() > 0.9  # the wall, over the box
    assert np.isnan(scan["obstacle_m"][behind]).mean() < 0.1  # the wall again, not the box
    assert np.isnan(scan["floor_m"][behind]).all()
    assert np.isfinite(scan["floor_m"][np.abs(phi) > 0.5]).all()  # past its edges


def test_obstacles_to_robot_height_but_not_the_floor_or_a_table_top() -> None:
    """`obstacle_m` sees what the robot would hit from 5 cm above the floor to `top_m`:
    a 10 cm step, a wall; not the floor, nor a table top above the robot it drives under."""
    table = {"type": "table", "center": [2.0, 0.0], "size": [1.0, 1.6], "height": 0.72}
    step = {"type": "box", "center": [1.0, 0.4], "size": [0.2, 0.4, 0.1]}
    frame = VirtualKinect(wall_world(4.0, [table, step]), Intrinsics.kinect(320), seed=2).render(
        0, 0, 0
    )
    scan = depth_to_scan(frame)
    phi = bearings(scan)
    obst = scan["obstacle_m"]
    wall = np.abs(np.tan(phi) * 4.0) < 0.5  # between the table's legs, to the wall
    d = obst[wall] * np.cos(phi[wall])
    legs = d < 1.9  # a beam that meets a table leg (0.05 m) first
    assert legs.mean() < 0.2 and np.allclose(d[~legs], 4.0, atol=0.1)  # not the table top
    left = (phi > math.atan2(0.25, 0.9)) & (phi < math.atan2(0.55, 0.9))  # on the step's face
    assert left.sum() > 20 and np.nanmax(obst[left] * np.cos(phi[left])) < 0.95
    band = scan["ranges_m"][left] * np.cos(phi[left])
    assert (np.isnan(band) | (band > 1.4)).all()  # the band (0.22-0.28 m) passes over it


def test_scan_fields_and_bad_frames():
    frame = VirtualKinect(wall_world(2.0), Intrinsics.kinect(320)).render(0, 0, 0, t=2.0)
    scan = depth_to_scan(frame)
    assert set(scan) == {
        "stamp_ns",
        "seq",
        "frame_id",
        "angle_min",
        "angle_increment",
        "range_min_m",
        "range_max_m",
        "ranges_m",
        "origin_forward_m",
        "floor_m",
        "obstacle_m",
    }
    assert not {"floor_m", "obstacle_m"} & set(depth_to_scan(frame, map_fields=False))
    assert scan["stamp_ns"] == frame["stamp_ns"] and scan["seq"] == frame["seq"]
    bad = dict(frame)
    del bad["fx"]
    with pytest.raises(ValueError, match="lacks field 'fx'"):
        depth_to_scan(bad)
    wrong = dict(frame, depth_mm=np.zeros((10, 10), np.uint16))
    with pytest.raises(ValueError, match="shape"):
        depth_to_scan(wrong)


def test_frames_and_scans_match_the_message_schemas():
    from common import codec, schemas

    frame = VirtualKinect(load_world("default"), Intrinsics.kinect(320)).render(1.0, 0.8, 0.0)
    schemas.get("DepthFrame").validate(frame)
    scan = depth_to_scan(frame)
    back = schemas.get("RangeScan").validate(codec.decode(codec.encode(scan)))
    np.testing.assert_array_equal(back["ranges_m"], scan["ranges_m"])  # NaN survives too
