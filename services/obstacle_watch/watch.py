"""The obstacle watch as one object driven by messages and a clock, with no bus.

    watch = ObstacleWatch(WatchParams(), robot="r1")
    watch.on_path(path); watch.on_pose(pose); watch.on_odom(odom); watch.on_motor(state)
    step = watch.on_frame(depth_frame, now_s)   # per DepthFrame
    step = watch.check_stale(now_s)             # between frames (timer)
    step.event  -> ObstacleEvent dict;  step.pause -> send MotionCommand "pause" now;
    step.patch  -> MapPatch dict to send to the map store (once per static obstacle)

Who stops, who resumes: the watch only ever pauses (fast stop, no round trip through the
navigator); the navigator resumes after a "dynamic"/"clear" event, and re-plans after a
"static" one. `now_s` is any monotonic clock in seconds; stamps in messages are taken from the
DepthFrame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.messages import (
    DepthFrame,
    MapPatch,
    MotionCommand,
    MotorState,
    ObstacleEvent,
    Odometry,
    Path,
    PoseEstimate,
)

from . import corridor as cor
from .classify import ObstacleClassifier
from .cluster import obstacle_cluster, patch_polygon
from .display import corridor_polygon, thin_points
from .floorfit import CALIBRATED, FloorFit, deviation_m, fit_floor
from .points import CameraGeometry, DepthProjector, Floor, projector_for
from .pose import PoseTracker, robot_to_map

XY = list[list[float]]  # [x, y] points, m
REFERENCE_PIXELS = 640 * 480  # min_points is given for this resolution


@dataclass(frozen=True)
class WatchParams:
    robot_width_m: float = 0.40
    width_margin_m: float = 0.03  # added on each side of the corridor
    robot_height_m: float = 0.28
    height_margin_m: float = 0.05  # points up to robot height + this
    floor_margin_m: float = 0.02  # band floor at zero range, above the (refitted) floor
    floor_noise_per_m2: float = 0.0015  # + this x depth^2 (Kinect depth noise, m per m^2)
    floor_residual_sigmas: float = 3.0  # + this x the refit's residual
    floor_refit: bool = True  # refit the floor plane where enough floor is seen
    # refit at most this often (frame stamps), and on any frame whose corridor is blocked
    floor_refit_period_s: float = 0.2
    floor_refit_tolerance_m: float = 0.005  # keep the band while the fit moves less than this
    persist_frames: int = 3  # frames an obstacle beyond stop_distance_m must persist
    range_m: float = 5.5  # corridor length along the path (the sensor range)
    no_path_lookahead_m: float = 1.0  # straight box ahead when there is no path or pose
    stop_distance_m: float = 0.8  # pause when the obstacle is this close along the path
    min_points: int = 20  # at 640x480, scaled by the pixel count (noise rejection)
    depth_window_m: float = 0.3  # min_points must lie within this depth of the first one
    static_after_s: float = 3.0  # still blocking this long after the robot stopped: static
    clear_after_s: float = 0.3  # gone this long: cleared
    dynamic_hold_s: float = 0.5  # "dynamic" is reported this long before "clear"
    stale_after_s: float = 0.5  # no depth frame for this long while moving: pause
    pause_repeat_s: float = 0.25  # re-send pause at most this often while still moving
    pixel_stride: int = 1  # use every n-th pixel in both directions
    cluster_tolerance_m: float = 0.05
    cluster_max_extent_m: float = 1.5
    patch_margin_m: float = 0.05
    patch_depth_m: float = 0.3  # the unseen depth behind an obstacle's near face

    def __post_init__(self) -> None:
        for name in (
            "robot_width_m",
            "robot_height_m",
            "range_m",
            "stop_distance_m",
            "static_after_s",
            "stale_after_s",
            "cluster_tolerance_m",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.min_points < 1 or self.pixel_stride < 1 or self.persist_frames < 1:
            raise ValueError("min_points, pixel_stride and persist_frames must be >= 1")
        for name in (
            "floor_noise_per_m2",
            "floor_residual_sigmas",
            "floor_refit_tolerance_m",
            "floor_refit_period_s",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    @property
    def half_width_m(self) -> float:
        return self.robot_width_m / 2 + self.width_margin_m


@dataclass
class Step:
    event: ObstacleEvent
    pause: bool = False
    patch: MapPatch | None = None
    points: np.ndarray | None = None  # band points of the frame (robot frame), for callers
    hit: cor.Hit | None = None


class ObstacleWatch:
    def __init__(
        self,
        params: WatchParams | None = None,
        robot: str = "r1",
        start_s: float = 0.0,
        calibrated: Floor = CALIBRATED,
    ) -> None:
        """`calibrated`: the floor the mount implies (z = 0; a sideways slope for a rolled
        camera, whose mount has no roll), kept when the frame's floor cannot be fitted."""
        self.p = params or WatchParams()
        self.calibrated = calibrated
        self.robot = robot
        self.classifier = ObstacleClassifier(
            self.p.static_after_s, self.p.clear_after_s, self.p.dynamic_hold_s
        )
        self.tracker = PoseTracker()
        self.waypoints: np.ndarray | None = None
        self.path_id = ""
        self.path_version = -1
        self.stale_paths = 0
        self.segment = 0
        self.motor_state = "idle"
        self.odom_moving = False
        self.motion_kind = ""  # the last motion commanded: forward, left or right
        self.last_frame_s: float | None = None
        self.started_s = start_s
        self.last_pause_s = -1e18
        self.patched = False
        self.stale = False
        self.frames = 0
        self.pauses = 0
        self.patches = 0
        self.seen_frames = 0  # consecutive frames the corridor was blocked
        self.floor = calibrated  # the floor plane the band is measured from
        self.floor_sigma_m = 0.0
        self.floor_fit: FloorFit | None = None
        self.floor_refits = 0
        self.floor_fits = 0  # fits made (at most one a period, plus blocked frames)
        self._fit_at: tuple[CameraGeometry, int] | None = None  # camera, stamp_ns of the last

    # ------------------------------------------------------------------ inputs
    def on_path(self, path: Path) -> None:
        """A new path restarts the watch (segment 0, classifier clear); the same path again
        (the planner and the navigator may both publish it) changes nothing, and so does a
        path for the same goal planned on an older map version than the one watched (the two
        publishers' messages may arrive in either order)."""
        goal_id, version = str(path.get("goal_id", "")), int(path.get("map_version", -1))
        if goal_id == self.path_id and version < self.path_version:
            self.stale_paths += 1
            return
        wp = path.get("waypoints") or []
        new = (
            None if path.get("status") != "OK" or len(wp) < 2 else np.asarray(wp, dtype=np.float64)
        )
        same = (new is None and self.waypoints is None) or (
            new is not None
            and self.waypoints is not None
            and new.shape == self.waypoints.shape
            and bool(np.all(new == self.waypoints))
        )
        if same and goal_id == self.path_id:
            return
        self.waypoints = new
        self.path_id, self.path_version = goal_id, version
        self.segment = 0
        self.patched = False
        self.classifier.reset()

    def on_pose(self, pose: PoseEstimate) -> None:
        self.tracker.on_pose(pose["x"], pose["y"], pose["theta"])

    def on_odom(self, odom: Odometry) -> None:
        self.tracker.on_odom(odom["x"], odom["y"], odom["theta"], odom.get("seq"))
        self.odom_moving = bool(odom["moving"])

    def on_motor(self, state: MotorState) -> None:
        self.motor_state = str(state["state"])

    def on_command(self, cmd: MotionCommand) -> None:
        if cmd["kind"] in ("forward", "left", "right"):
            self.motion_kind = str(cmd["kind"])

    @property
    def moving(self) -> bool:
        return self.motor_state == "moving" or self.odom_moving

    # ------------------------------------------------------------------ per frame
    def corridor(self) -> cor.Corridor:
        pose = self.tracker.current()
        if self.waypoints is None or pose is None:
            return cor.straight(self.p.no_path_lookahead_m, self.p.half_width_m, self.segment)
        self.segment = cor.locate(self.waypoints, pose[:2], self.segment)
        return cor.along_path(
            self.waypoints, pose, self.segment, self.p.range_m, self.p.half_width_m
        )

    def min_points_for(self, pixels: int) -> int:
        return max(3, round(self.p.min_points * pixels / REFERENCE_PIXELS))

    def on_frame(self, frame: DepthFrame, now_s: float) -> Step:
        p = self.p
        g = CameraGeometry.of_frame(frame)
        depth = np.asarray(frame["depth_mm"])
        stamp_ns = int(frame["stamp_ns"])
        fitted = p.floor_refit and self._fit_due(g, stamp_ns)
        if fitted:
            self._refit_floor(depth, g, stamp_ns)
        corridor = self.corridor()
        pts, hit = self._check(g, depth, corridor)
        if p.floor_refit and not fitted and hit.blocked and self._refit_floor(depth, g, stamp_ns):
            # what is reported or stopped for rests on this frame's floor, not an older one
            pts, hit = self._check(g, depth, corridor)
        xy = pts[:, :2]
        self.last_frame_s, self.stale = now_s, False
        self.frames += 1
        # something close stops on its first frame; farther, noise must not: it must persist
        self.seen_frames = self.seen_frames + 1 if hit.blocked else 0
        in_stop = hit.blocked and hit.distance_m <= p.stop_distance_m
        blocked = in_stop or (hit.blocked and self.seen_frames >= p.persist_frames)
        before = self.classifier.state
        state = self.classifier.update(now_s, blocked, in_stop, self.moving)
        reason = "within stopping distance" if in_stop else ""
        patch = None
        if state == "static" and before != "static" and not self.patched:
            patch, why = self._patch(xy, hit, int(frame["stamp_ns"]))
            reason = why
        pause = (in_stop or state == "static") and blocked and self._pause_due(now_s)
        event: ObstacleEvent = {
            "stamp_ns": int(frame["stamp_ns"]),
            "blocked": bool(blocked),
            "distance_m": float(max(0.0, hit.distance_m)) if blocked else 0.0,
            "segment": int(hit.segment if blocked else self.segment),
            "points": int(hit.points),
            "state": state,
            "reason": reason,
        }
        event["corridor"], event["blocking_points"] = self._shown(corridor, xy, hit)
        return Step(event, pause, patch, pts, hit)

    def band(self, g: CameraGeometry) -> DepthProjector:
        """The projector of the band above the floor in use, for camera `g` (cached)."""
        p = self.p
        return projector_for(
            g,
            self.band_floor_m,
            p.robot_height_m + p.height_margin_m,
            p.pixel_stride,
            self.floor,
            p.floor_noise_per_m2,
        )

    def _check(
        self, g: CameraGeometry, depth: np.ndarray, corridor: cor.Corridor
    ) -> tuple[np.ndarray, cor.Hit]:
        """The band's points of this frame and the corridor check on them."""
        proj = self.band(g)
        pts = proj.points(depth)
        need = self.min_points_for(proj.pixels)
        return pts, cor.check(corridor, pts[:, :2], need, self.p.depth_window_m)

    def stale_due_s(self) -> float | None:
        """When (monotonic s) the frames turn stale without a new one; None once they are."""
        if self.stale:
            return None
        last = self.last_frame_s if self.last_frame_s is not None else self.started_s
        return last + self.p.stale_after_s

    def check_stale(self, now_s: float, stamp_ns: int) -> Step | None:
        """A "stale" step when no frame came for stale_after_s (pausing if moving), else None."""
        last = self.last_frame_s if self.last_frame_s is not None else self.started_s
        age = now_s - last
        if age < self.p.stale_after_s:
            return None
        self.stale = True
        event: ObstacleEvent = {
            "stamp_ns": int(stamp_ns),
            "blocked": True,
            "distance_m": 0.0,
            "segment": int(self.segment),
            "points": 0,
            "state": "stale",
            "reason": f"no depth frame for {age:.2f} s",
        }
        return Step(event, self._pause_due(now_s))

    # ------------------------------------------------------------------ helpers
    @property
    def band_floor_m(self) -> float:
        """Bottom of the band at zero range, above the floor plane in use (m)."""
        p = self.p
        tol = p.floor_refit_tolerance_m if p.floor_refit else 0.0
        return p.floor_margin_m + tol + p.floor_residual_sigmas * self.floor_sigma_m

    def _fit_due(self, g: CameraGeometry, stamp_ns: int) -> bool:
        """A floor fit is due on the first frame, a new camera, and `floor_refit_period_s`
        (either way: a source may restart its clock) after the last fit."""
        if self._fit_at is None or self._fit_at[0] != g:
            return True
        return abs(stamp_ns - self._fit_at[1]) >= self.p.floor_refit_period_s * 1e9

    def _refit_floor(self, depth: np.ndarray, g: CameraGeometry, stamp_ns: int) -> bool:
        """Follow the frame's floor, changing the band (a new projector) only when the fit
        moved by more than the tolerance the band allows for; True when it changed."""
        fit = fit_floor(depth, g, max_range_m=min(self.p.range_m, 4.5), calibrated=self.calibrated)
        self.floor_fit, self._fit_at = fit, (g, stamp_ns)
        self.floor_fits += 1
        plane = fit.plane if fit.ok else self.calibrated
        sigma = math.ceil(fit.residual_m * 1000.0) / 1000.0 if fit.ok else 0.0  # whole mm
        moved = deviation_m(plane, self.floor, self.p.range_m) > self.p.floor_refit_tolerance_m
        if moved or abs(sigma - self.floor_sigma_m) >= 0.002:
            self.floor, self.floor_sigma_m = plane, sigma
            self.floor_refits += 1
            return True
        return False

    def _shown(self, corridor: cor.Corridor, xy: np.ndarray, hit: cor.Hit) -> tuple[XY, XY]:
        """The event's `corridor` polygon and `blocking_points`, in the map frame (rounded to
        mm), for people watching; empty without a pose to place them."""
        pose = self.tracker.current()
        if pose is None:
            return [], []
        poly, pts = corridor_polygon(corridor), thin_points(xy, hit.mask)
        return (
            np.round(robot_to_map(poly, pose), 3).tolist(),
            np.round(robot_to_map(pts, pose), 3).tolist(),
        )

    def _pause_due(self, now_s: float) -> bool:
        # a turn in place sweeps only the footprint's circle, not the corridor ahead
        turning = self.motion_kind in ("left", "right")
        if not self.moving or turning or now_s - self.last_pause_s < self.p.pause_repeat_s:
            return False
        self.last_pause_s = now_s
        self.pauses += 1
        return True

    def _patch(self, xy: np.ndarray, hit: cor.Hit, stamp_ns: int) -> tuple[MapPatch | None, str]:
        pose = self.tracker.current()
        if pose is None:
            return None, "static obstacle, but no pose to place it in the map"
        idx = obstacle_cluster(
            xy, hit.mask, self.p.cluster_tolerance_m, self.p.cluster_max_extent_m
        )
        if idx.size == 0:
            return None, "static obstacle, but no cluster"
        seen = robot_to_map(xy[idx], pose)
        # the camera sees only the near face: extend it along the view by the depth an obstacle
        # is assumed to have, so the re-plan does not squeeze through behind the face
        ahead = self.p.patch_depth_m * np.array([np.cos(pose[2]), np.sin(pose[2])])
        poly = patch_polygon(np.vstack([seen, seen + ahead]), self.p.patch_margin_m)
        self.patched = True
        self.patches += 1
        d = hit.distance_m
        return (
            {
                "stamp_ns": stamp_ns,
                "robot": self.robot,
                "op": "add",
                "reason": f"static obstacle {d:.2f} m ahead on segment {hit.segment}",
                "polygon": poly,
            },
            f"static obstacle: {idx.size} points patched",
        )
