"""Our messages (dicts as decoded by common.codec) as Foxglove schema objects.

Frames: `map` (the site map), `odom` (encoder dead reckoning), `base_link` (the robot's rotation
centre, x forward, z up) and `camera` (optical: z along the view, x right, y down). Each
`*_to_*` function is pure; `Converter` keeps what a message alone does not carry (the latest
odometry for map->odom, the driven track, the depth rate limit).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from foxglove import messages as fx

from common.gridmap import GridMap
from common.messages import DepthFrame, Map, NavState, ObstacleEvent, Odometry, Path, PoseEstimate

# (topic, Foxglove message) pairs, in the order they should be logged
Out = list[tuple[str, Any]]
# the robot's keys the converter reads (kinbot/<robot>/<suffix>), with their schemas; the
# simulator's own (kinbot/sim/...) are left out: its depth would double the robot's
INPUTS = {
    "pose": "PoseEstimate",
    "odom": "Odometry",
    "path": "Path",
    "depth": "DepthFrame",
    "obstacle": "ObstacleEvent",
    "nav/state": "NavState",
}
# every topic the converter writes (deploy/foxglove/layout.json shows them)
TOPICS = (
    "/map",
    "/tf",
    "/robot",
    "/track",
    "/path",
    "/depth",
    "/depth/points",
    "/obstacle",
    "/obstacle/points",
    "/log",
)

# occupancy cell colours (RGBA): free, occupied, unknown
FREE_RGBA = (255, 255, 255, 255)
OCCUPIED_RGBA = (0, 0, 0, 255)
UNKNOWN_RGBA = (128, 128, 128, 128)
ROBOT_SIZE_M = (0.4, 0.36, 0.3)  # drawn as a box of this length, width, height
TRACK_MAX_POSES = 5000  # the driven track keeps the latest this many poses


def stamp(ns: int) -> fx.Timestamp:
    return fx.Timestamp(int(ns) // 1_000_000_000, int(ns) % 1_000_000_000)


def yaw_quat(theta_rad: float) -> fx.Quaternion:
    return fx.Quaternion(x=0.0, y=0.0, z=math.sin(theta_rad / 2), w=math.cos(theta_rad / 2))


def planar_pose(x_m: float, y_m: float, theta_rad: float, z_m: float = 0.0) -> fx.Pose:
    return fx.Pose(position=fx.Vector3(x=x_m, y=y_m, z=z_m), orientation=yaw_quat(theta_rad))


def compose(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, ...]:
    """Planar transform a∘b, each (x m, y m, theta rad)."""
    ax, ay, at = a
    bx, by, bt = b
    c, s = math.cos(at), math.sin(at)
    return (ax + c * bx - s * by, ay + s * bx + c * by, at + bt)


def invert(a: tuple[float, float, float]) -> tuple[float, float, float]:
    x, y, t = a
    c, s = math.cos(t), math.sin(t)
    return (-c * x - s * y, s * x - c * y, -t)


def map_to_grid(msg: Map) -> fx.Grid:
    """The occupancy layer as RGBA cells (row 0 = lowest y, as in the Map) plus the raw value as
    a uint8 `occ` field (0 free, 100 occupied, 255 unknown)."""
    occ = np.asarray(msg["occ"], dtype=np.int8).reshape(msg["height"], msg["width"])
    rgba = np.empty((*occ.shape, 5), dtype=np.uint8)
    rgba[..., :4] = UNKNOWN_RGBA
    rgba[occ == 0, :4] = FREE_RGBA
    rgba[occ > 0, :4] = OCCUPIED_RGBA
    rgba[..., 4] = occ.view(np.uint8)
    u8 = fx.PackedElementFieldNumericType.Uint8
    fields = [
        fx.PackedElementField(name=n, offset=i, type=u8)
        for i, n in enumerate(("red", "green", "blue", "alpha", "occ"))
    ]
    ox, oy = (float(v) for v in msg["origin"][:2])
    yaw = float(msg["origin"][2]) if len(msg["origin"]) > 2 else 0.0
    res = float(msg["resolution_m"])
    return fx.Grid(
        timestamp=stamp(msg["stamp_ns"]),
        frame_id="map",
        pose=planar_pose(ox, oy, yaw),
        column_count=int(msg["width"]),
        cell_size=fx.Vector2(x=res, y=res),
        row_stride=int(msg["width"]) * 5,
        cell_stride=5,
        fields=fields,
        data=rgba.tobytes(),
    )


def map_message(grid: GridMap, site: str, stamp_ns: int | None = None) -> Map:
    """A Map message (occ layer) back from the map client's grid."""
    h, w = grid.shape
    return {
        "stamp_ns": time.time_ns() if stamp_ns is None else stamp_ns,
        "site": site,
        "version": grid.version,
        "resolution_m": grid.resolution_m,
        "origin": [grid.origin_xy_m[0], grid.origin_xy_m[1]],
        "width": w,
        "height": h,
        "occ": grid.occ,
    }


def pose_to_robot(msg: PoseEstimate) -> fx.SceneUpdate:
    """The robot as a box with a heading arrow at the estimated pose (map frame); blue once the
    localiser has converged, orange before."""
    colour = (
        fx.Color(r=0.1, g=0.4, b=1.0, a=0.9)
        if msg["converged"]
        else fx.Color(r=1.0, g=0.6, b=0.1, a=0.9)
    )
    length, width, height = ROBOT_SIZE_M
    entity = fx.SceneEntity(
        timestamp=stamp(msg["stamp_ns"]),
        frame_id="map",
        id="robot",
        cubes=[
            fx.CubePrimitive(
                pose=planar_pose(msg["x"], msg["y"], msg["theta"], height / 2),
                size=fx.Vector3(x=length, y=width, z=height),
                color=colour,
            )
        ],
        arrows=[
            fx.ArrowPrimitive(
                pose=planar_pose(msg["x"], msg["y"], msg["theta"], height + 0.02),
                shaft_length=0.3,
                shaft_diameter=0.04,
                head_length=0.1,
                head_diameter=0.1,
                color=colour,
            )
        ],
    )
    return fx.SceneUpdate(entities=[entity])


def path_to_scene(msg: Path) -> fx.SceneUpdate:
    """The planned path as a green line strip 2 cm above the floor (map frame)."""
    points = [fx.Point3(x=float(w[0]), y=float(w[1]), z=0.02) for w in msg["waypoints"]]
    entity = fx.SceneEntity(
        timestamp=stamp(msg["stamp_ns"]),
        frame_id="map",
        id="path",
        lines=[
            fx.LinePrimitive(
                type=fx.LinePrimitiveLineType.LineStrip,
                thickness=0.05,
                points=points,
                color=fx.Color(r=0.1, g=0.8, b=0.2, a=1.0),
            )
        ],
    )
    return fx.SceneUpdate(entities=[entity])


def camera_transform(msg: DepthFrame) -> fx.FrameTransform:
    """base_link -> camera from the frame's mount: the camera `forward_m` ahead and `height_m`
    above the floor, pitched down by `pitch_rad`, optical axes."""
    m = msg["mount"]
    p = float(m["pitch_rad"])
    # optical (z view, x right, y down) in base axes, then pitched about base y
    optical = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    pitch = np.array(
        [[math.cos(p), 0.0, math.sin(p)], [0.0, 1.0, 0.0], [-math.sin(p), 0.0, math.cos(p)]]
    )
    q = rotation_quat(pitch @ optical)
    return fx.FrameTransform(
        timestamp=stamp(msg["stamp_ns"]),
        parent_frame_id="base_link",
        child_frame_id="camera",
        translation=fx.Vector3(x=float(m["forward_m"]), y=0.0, z=float(m["height_m"])),
        rotation=q,
    )


def rotation_quat(r: np.ndarray) -> fx.Quaternion:
    """The unit quaternion of a proper 3x3 rotation matrix."""
    w = math.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1.0 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    return fx.Quaternion(x=x, y=y, z=z, w=w)


def planar_transform(
    parent: str, child: str, xyt: tuple[float, ...], stamp_ns: int
) -> fx.FrameTransform:
    return fx.FrameTransform(
        timestamp=stamp(stamp_ns),
        parent_frame_id=parent,
        child_frame_id=child,
        translation=fx.Vector3(x=xyt[0], y=xyt[1], z=0.0),
        rotation=yaw_quat(xyt[2]),
    )


def depth_to_image(msg: DepthFrame, stride: int = 1) -> fx.RawImage:
    """The depth image as 16UC1 millimetres (0 = no return), every `stride`-th pixel."""
    depth = np.ascontiguousarray(np.asarray(msg["depth_mm"], dtype=np.uint16)[::stride, ::stride])
    h, w = depth.shape
    return fx.RawImage(
        timestamp=stamp(msg["stamp_ns"]),
        frame_id="camera",
        width=w,
        height=h,
        encoding="16UC1",
        step=w * 2,
        data=depth.astype("<u2").tobytes(),
    )


def depth_to_cloud(msg: DepthFrame, stride: int = 4) -> fx.PointCloud:
    """The depth returns within the frame's range as float32 x, y, z points in metres (camera
    frame), every `stride`-th pixel: what the obstacle watch looks at."""
    depth = np.asarray(msg["depth_mm"], dtype=np.uint16)
    v, u = np.mgrid[0 : depth.shape[0] : stride, 0 : depth.shape[1] : stride]
    z = depth[v, u].astype(np.float32) / 1000.0
    keep = (z > 0) & (z >= msg["min_range_m"]) & (z <= msg["max_range_m"])
    z, u, v = z[keep], u[keep], v[keep]
    x = (u - msg["cx"]) / msg["fx"] * z
    y = (v - msg["cy"]) / msg["fy"] * z
    return xyz_cloud(np.stack([x, y, z], axis=1), "camera", msg["stamp_ns"])


def xyz_cloud(xyz: np.ndarray, frame_id: str, stamp_ns: int) -> fx.PointCloud:
    """Points [N, 3] (m) as a float32 x, y, z PointCloud in `frame_id`."""
    f32 = fx.PackedElementFieldNumericType.Float32
    return fx.PointCloud(
        timestamp=stamp(stamp_ns),
        frame_id=frame_id,
        pose=planar_pose(0.0, 0.0, 0.0),
        point_stride=12,
        fields=[fx.PackedElementField(name=n, offset=4 * i, type=f32) for i, n in enumerate("xyz")],
        data=np.ascontiguousarray(xyz, dtype="<f4").tobytes(),
    )


CLEAR_RGBA = (0.0, 0.6, 0.55, 0.25)  # the corridor while clear; red when blocked
BLOCKED_RGBA = (1.0, 0.1, 0.1, 0.25)
POINTS_Z_M = 0.05  # the blocking points (2D in the event) are drawn this high


def obstacle_to_scene(msg: ObstacleEvent) -> fx.SceneUpdate:
    """The corridor the watch checks (map frame) as a translucent band (a triangle list) with
    its outline (a line loop), teal while clear, red when blocked. An event without a corridor
    (no pose, stale, or an older recording) shows a blocking obstacle as a red box `distance_m`
    ahead of the robot (base_link); when clear too, the entity is deleted."""
    t = stamp(msg["stamp_ns"])
    corridor = msg.get("corridor") or []
    if len(corridor) >= 3:
        r, g, b, a = BLOCKED_RGBA if msg["blocked"] else CLEAR_RGBA
        colour, edge = fx.Color(r=r, g=g, b=b, a=a), fx.Color(r=r, g=g, b=b, a=0.9)
        pts = [fx.Point3(x=float(x), y=float(y), z=0.01) for x, y in corridor]
        entity = fx.SceneEntity(
            timestamp=t,
            frame_id="map",
            id="obstacle",
            triangles=[fx.TriangleListPrimitive(points=pts, color=colour, indices=band(len(pts)))],
            lines=[
                fx.LinePrimitive(
                    type=fx.LinePrimitiveLineType.LineLoop, thickness=0.02, points=pts, color=edge
                )
            ],
        )
        return fx.SceneUpdate(entities=[entity])
    if not msg["blocked"]:
        return fx.SceneUpdate(deletions=[fx.SceneEntityDeletion(timestamp=t, id="obstacle")])
    entity = fx.SceneEntity(
        timestamp=t,
        frame_id="base_link",
        id="obstacle",
        frame_locked=True,
        cubes=[
            fx.CubePrimitive(
                pose=planar_pose(float(msg["distance_m"]), 0.0, 0.0, 0.25),
                size=fx.Vector3(x=0.1, y=0.5, z=0.5),
                color=fx.Color(r=1.0, g=0.1, b=0.1, a=0.6),
            )
        ],
    )
    return fx.SceneUpdate(entities=[entity])


def band(n: int) -> list[int]:
    """Triangle indices filling a corridor polygon of `n` vertices: its first half is the left
    edge out along the path, its second the right edge back, so vertex i faces n - 1 - i.
    Two triangles for each step along the band; none for an odd `n` (no such pairing)."""
    if n % 2:
        return []
    out = []
    for i in range(n // 2 - 1):
        a, b, c, d = i, i + 1, n - 2 - i, n - 1 - i  # left i, left i+1, right i+1, right i
        out += [a, b, d, b, c, d]
    return out


def obstacle_to_cloud(msg: ObstacleEvent) -> fx.PointCloud:
    """The blocking points of the event as float32 x, y, z in metres, frame `map`, drawn
    `POINTS_Z_M` above the floor; an empty cloud when there are none (it replaces the last)."""
    xy = np.asarray(msg.get("blocking_points") or np.zeros((0, 2)), dtype=np.float64)
    xyz = np.column_stack([xy[:, :2], np.full(len(xy), POINTS_Z_M)])
    return xyz_cloud(xyz, "map", msg["stamp_ns"])


NAV_LEVELS = {"failed": fx.LogLevel.Error, "paused": fx.LogLevel.Warning}


def nav_to_log(msg: NavState) -> fx.Log:
    goal = msg.get("goal")
    text = f"{msg['state']} goal {msg.get('goal_id', '')}"
    if goal:
        text += f" at ({goal[0]:.2f}, {goal[1]:.2f})"
    text += f" segment {msg['segment']}/{msg['segments']} progress {msg['progress']:.0%}"
    if msg.get("reason"):
        text += f": {msg['reason']}"
    return fx.Log(
        timestamp=stamp(msg["stamp_ns"]),
        level=NAV_LEVELS.get(msg["state"], fx.LogLevel.Info),
        message=text,
        name="navigator",
    )


def obstacle_to_log(msg: ObstacleEvent) -> fx.Log:
    text = f"obstacle {msg['state']}: {msg['points']} points at {msg['distance_m']:.2f} m"
    if msg.get("reason"):
        text += f" ({msg['reason']})"
    level = fx.LogLevel.Warning if msg["blocked"] else fx.LogLevel.Info
    return fx.Log(
        timestamp=stamp(msg["stamp_ns"]), level=level, message=text, name="obstacle_watch"
    )


@dataclass
class Converter:
    """Turns a stream of our messages into Foxglove topics. `depth_period_ns` rate-limits the
    depth image and cloud (0 = every frame); `depth_stride` downsamples the image; the track
    keeps a pose `track_step_m` from the last kept one and is sent only when it grows."""

    depth_period_ns: int = 0
    depth_stride: int = 1
    cloud_stride: int = 4
    track_step_m: float = 0.05
    odom: tuple[float, float, float] = (0.0, 0.0, 0.0)  # odom -> base_link, latest
    track: list[fx.Pose] = field(default_factory=list)
    _track_end: tuple[float, float] | None = None  # (x, y) m of the last kept pose
    _last_depth_ns: int = -(1 << 62)
    _last_nav: tuple[Any, ...] = ()
    _last_obstacle: str = ""

    def convert(self, schema: str, msg: Any) -> Out:
        """The Foxglove messages for one of ours (schema = its schema name); [] for a message
        that has no picture."""
        if schema == "Map" and "occ" in msg:
            return [("/map", map_to_grid(msg))]
        if schema == "PoseEstimate":
            return self._pose(msg)
        if schema == "Odometry":
            return self._odom(msg)
        if schema == "Path":
            return [("/path", path_to_scene(msg))]
        if schema == "DepthFrame":
            return self._depth(msg)
        if schema == "ObstacleEvent":
            return self._obstacle(msg)
        if schema == "NavState":
            return self._nav(msg)
        return []

    # the log gets a line per change, not per message (nav state comes at 4 Hz, the watch's
    # events at the depth rate)
    def _nav(self, msg: NavState) -> Out:
        now = (msg["state"], msg.get("goal_id"), msg["segment"], msg.get("reason"))
        if now == self._last_nav:
            return []
        self._last_nav = now
        return [("/log", nav_to_log(msg))]

    def _obstacle(self, msg: ObstacleEvent) -> Out:
        out: Out = [
            ("/obstacle", obstacle_to_scene(msg)),
            ("/obstacle/points", obstacle_to_cloud(msg)),
        ]
        if msg["state"] != self._last_obstacle:
            self._last_obstacle = msg["state"]
            out.append(("/log", obstacle_to_log(msg)))
        return out

    def _pose(self, msg: PoseEstimate) -> Out:
        base = (float(msg["x"]), float(msg["y"]), float(msg["theta"]))
        map_odom = compose(base, invert(self.odom))
        t = msg["stamp_ns"]
        out: Out = [
            ("/tf", fx.FrameTransforms(transforms=[planar_transform("map", "odom", map_odom, t)])),
            ("/robot", pose_to_robot(msg)),
        ]
        # a full track is 210 kB: sent when it grows, not with every pose (30 Hz)
        end = self._track_end
        if end is None or math.dist(end, base[:2]) >= self.track_step_m:
            self._track_end = (base[0], base[1])
            self.track.append(planar_pose(*base))
            del self.track[:-TRACK_MAX_POSES]
            track = fx.PosesInFrame(timestamp=stamp(t), frame_id="map", poses=list(self.track))
            out.append(("/track", track))
        return out

    def _odom(self, msg: Odometry) -> Out:
        self.odom = (float(msg["x"]), float(msg["y"]), float(msg["theta"]))
        tf = planar_transform("odom", "base_link", self.odom, msg["stamp_ns"])
        return [("/tf", fx.FrameTransforms(transforms=[tf]))]

    def _depth(self, msg: DepthFrame) -> Out:
        t = int(msg["stamp_ns"])
        if 0 <= t - self._last_depth_ns < self.depth_period_ns:
            return []
        self._last_depth_ns = t
        return [
            ("/tf", fx.FrameTransforms(transforms=[camera_transform(msg)])),
            ("/depth", depth_to_image(msg, self.depth_stride)),
            ("/depth/points", depth_to_cloud(msg, self.cloud_stride)),
        ]
