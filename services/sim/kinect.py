"""Virtual Kinect v1: depth frames ray-cast from the true camera pose in a world.

Frames: camera optical frame x right, y down, z forward; depth = z in millimetres (uint16),
0 = no return. The robot frame is x forward, y left, z up, origin on the floor under the
rotation centre; the camera sits `mount.forward_m` ahead of it, `mount.height_m` above the floor,
pitched down by `mount.pitch_rad`.

Error model (Kinect v1, after Khoshelham & Elberink 2012): depth comes from disparity measured
in 1/8-pixel steps, so depth is quantised in steps that grow with z^2 (about 3 mm at 1 m, 7 cm at
5 m); random disparity noise gives sigma_z = k z^2 (k = 1.6e-3 /m: 1.6 mm at 1 m, 4 cm at 5 m);
pixels at grazing incidence, on the far side of depth edges (mixed pixels), and in the IR
projector's shadow (a band left of every foreground object, fx * b * (1/z_near - 1/z_far) px
wide) are missing; nothing outside min..max range. All noise comes from one seeded numpy
Generator.

Speed: ray directions are precomputed per resolution; the static world is one
`RaycastingScene` built once; each actor has its own small scene in its own frame, and only the
rays inside the actor's projected bounding box are cast against it. By default (`adaptive`)
only every other pixel in each direction is cast; a 2x2 block whose four corners hit one plane
is filled by interpolating inverse depth, which is exact for planes, and every other block is
cast in full, so edges stay exact; only objects thinner than about 2 px can slip through.
An instance reuses its ray buffers: use one per thread.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common import messages
from common.camera import camera_pose
from common.o3d import o3d
from services.sim.world import World
from services.sim.world_geometry import Solid, rotate_rows, solid_mesh


@dataclass(frozen=True)
class Intrinsics:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def kinect(cls, width: int = 640) -> Intrinsics:
        """Kinect v1 depth camera: 640x480, fx = fy = 525 px (57 x 43 deg); 320x240 halves it."""
        if width not in (640, 320, 160):
            raise ValueError(f"Kinect width must be 640, 320 or 160, got {width}")
        s = width / 640
        return cls(
            width, width * 3 // 4, 525.0 * s, 525.0 * s, (640 * s - 1) / 2, (480 * s - 1) / 2
        )

    def fov_deg(self) -> tuple[float, float]:
        return (
            math.degrees(2 * math.atan(self.width / 2 / self.fx)),
            math.degrees(2 * math.atan(self.height / 2 / self.fy)),
        )


@dataclass(frozen=True)
class Mount:
    height_m: float = 0.25
    forward_m: float = 0.0
    pitch_rad: float = 0.0  # positive = looking down

    def as_dict(self) -> messages.Mount:
        return {"height_m": self.height_m, "forward_m": self.forward_m, "pitch_rad": self.pitch_rad}


@dataclass(frozen=True)
class NoiseModel:
    enabled: bool = True
    baseline_m: float = 0.075  # IR projector to IR camera
    focal_full_px: float = 580.0  # disparity is measured on the full-resolution IR image
    disparity_step_px: float = 1 / 8
    sigma_k_per_m: float = 1.6e-3  # sigma_z = k z^2
    grazing_start_deg: float = 72.0  # incidence from the normal where pixels start to vanish
    grazing_full_deg: float = 84.0  # ... and where all are gone
    edge_jump: float = 0.04  # relative depth jump between neighbours that makes an edge
    edge_dropout: float = 0.8  # probability the far pixel at an edge is missing
    dropout: float = 0.002  # isolated random holes
    projector_shadow: bool = True  # the IR projector sits `baseline_m` to the camera's right

    def sigma_m(self, z_m: np.ndarray | float) -> np.ndarray | float:
        return self.sigma_k_per_m * np.square(z_m)

    def step_m(self, z_m: np.ndarray | float) -> np.ndarray | float:
        """Depth quantisation step at depth z."""
        return np.square(z_m) * self.disparity_step_px / (self.focal_full_px * self.baseline_m)


def camera_to_world(x: float, y: float, theta: float, mount: Mount) -> np.ndarray:
    """4x4 pose of the camera optical frame in the world for robot pose (x, y, theta)."""
    return camera_pose(x, y, theta, mount.height_m, mount.forward_m, mount.pitch_rad)


@dataclass
class _ActorScene:
    shape: Solid
    scene: o3d.t.geometry.RaycastingScene
    corners: np.ndarray  # [8, 3] bounding box corners in the actor frame


@dataclass
class _PosedActor:
    scene: _ActorScene
    rot: np.ndarray  # actor -> world rotation (float32 3x3)
    trans: np.ndarray  # actor origin in the world (float32 [3])
    box: tuple[int, int, int, int]  # r0, r1, c0, c1: pixels its bounding box covers


@dataclass
class VirtualKinect:
    """Renders DepthFrame dicts of a world from robot poses.

    `render(x, y, theta, t)` places the camera by `mount` on a robot at (x, y, theta) (world
    frame, m / rad) and shows the actors where they are at simulation time t (s).
    """

    world: World
    intrinsics: Intrinsics = field(default_factory=Intrinsics.kinect)
    mount: Mount = field(default_factory=Mount)
    noise: NoiseModel = field(default_factory=NoiseModel)
    seed: int = 0
    min_range_m: float = 0.5
    max_range_m: float = 5.5
    frame_id: str = "camera_depth"
    with_actors: bool = True
    # cast a quarter of the rays and fill planar 2x2 blocks (exact for planes); objects
    # thinner than 2 px can be missed. False: one ray per pixel.
    adaptive: bool = True
    _seq: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        k = self.intrinsics
        if k.width % 2 or k.height % 2:
            raise ValueError(f"image size must be even, got {k.width}x{k.height}")
        u, v = np.meshgrid(
            np.arange(k.width, dtype=np.float32), np.arange(k.height, dtype=np.float32)
        )
        dirs = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], axis=-1)
        # unit-z directions: the ray parameter t_hit is the depth z itself
        self._dirs = np.ascontiguousarray(dirs.reshape(-1, 3), dtype=np.float32)
        self._inv_len = (1.0 / np.linalg.norm(self._dirs, axis=1)).astype(np.float32)
        self._u = u.ravel().astype(np.int32)
        self._v = v.ravel().astype(np.int32)
        self._u_row = u  # float32 [H, W] column of each pixel
        n = k.width * k.height
        self._rays = np.empty((n, 6), dtype=np.float32)
        self._rays_t = o3d.core.Tensor.from_numpy(self._rays)
        # the adaptive mode's samples: even pixels, one row and column past the edge
        cu, cv = np.meshgrid(
            np.arange(0, k.width + 1, 2, dtype=np.float32),
            np.arange(0, k.height + 1, 2, dtype=np.float32),
        )
        cd = np.stack([(cu - k.cx) / k.fx, (cv - k.cy) / k.fy, np.ones_like(cu)], axis=-1)
        self._c_dirs = np.ascontiguousarray(cd.reshape(-1, 3), dtype=np.float32)
        self._c_inv_len = (1.0 / np.linalg.norm(self._c_dirs, axis=1)).astype(np.float32)
        self._c_u = cu.ravel().astype(np.int32)
        self._c_v = cv.ravel().astype(np.int32)
        self._c_rays = np.empty((len(self._c_dirs), 6), dtype=np.float32)
        self._c_rays_t = o3d.core.Tensor.from_numpy(self._c_rays)
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(self.world.static_mesh()))
        self._actors: list[tuple[Any, _ActorScene]] = []
        for a in self.world.actors:
            shape = a.shape()
            sc = o3d.t.geometry.RaycastingScene()
            sc.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(solid_mesh(shape, local=True)))
            r = max(shape.radius, math.hypot(shape.sx, shape.sy) / 2)
            corners = np.array(
                [
                    [sx * r, sy * r, z]
                    for sx in (-1, 1)
                    for sy in (-1, 1)
                    for z in (shape.z0, shape.z1)
                ]
            )
            self._actors.append((a, _ActorScene(shape, sc, corners)))
        self._rng = np.random.default_rng(self.seed)
        # banks of noise read at a random offset per frame: drawing 3 x 307k fresh samples
        # would take ~3 ms of a 15 ms frame budget
        bank = 4 * n
        nm = self.noise
        self._normal_bank = self._rng.standard_normal(bank, dtype=np.float32)
        # a pixel is kept if |cos incidence| > its threshold: uniform between the cosines of
        # the full and start grazing angles (so the chance of a return ramps down), and
        # never for the isolated random holes
        c_start = math.cos(math.radians(nm.grazing_start_deg))
        c_full = math.cos(math.radians(nm.grazing_full_deg))
        u = self._rng.random(bank, dtype=np.float32)
        self._keep_threshold_bank = np.where(
            u < nm.dropout,
            np.float32(np.inf),
            np.float32(c_full) + u * np.float32(c_start - c_full),
        ).astype(np.float32)
        self._edge_drop_bank = self._rng.random(bank, dtype=np.float32) < nm.edge_dropout

    # ------------------------------------------------------------ public

    def render(
        self,
        x: float,
        y: float,
        theta: float,
        t: float = 0.0,
        stamp_ns: int | None = None,
        seq: int | None = None,
    ) -> messages.DepthFrame:
        """A DepthFrame for the robot at (x, y, theta) at simulation time t."""
        depth_mm = self.render_pose(camera_to_world(x, y, theta, self.mount), t)
        return self.frame(depth_mm, stamp_ns if stamp_ns is not None else round(t * 1e9), seq)

    def frame(
        self, depth_mm: np.ndarray, stamp_ns: int, seq: int | None = None
    ) -> messages.DepthFrame:
        k = self.intrinsics
        if seq is None:
            seq = self._seq
        self._seq = seq + 1
        return {
            "stamp_ns": int(stamp_ns),
            "seq": int(seq),
            "frame_id": self.frame_id,
            "width": k.width,
            "height": k.height,
            "fx": k.fx,
            "fy": k.fy,
            "cx": k.cx,
            "cy": k.cy,
            "depth_mm": depth_mm,
            "min_range_m": self.min_range_m,
            "max_range_m": self.max_range_m,
            "mount": self.mount.as_dict(),
        }

    def render_pose(self, cam_to_world: np.ndarray, t: float | None = 0.0) -> np.ndarray:
        """Noisy depth (uint16 mm [H, W]) from a camera pose (4x4, optical frame -> world)."""
        z, cos_inc = self.true_depth(cam_to_world, t)
        return self.apply_noise(z, cos_inc)

    def true_depth(
        self, cam_to_world: np.ndarray, t: float | None = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Depth z (m, inf = nothing hit) and |cos| of the incidence angle, [H, W]."""
        actors = self._posed_actors(cam_to_world, t)
        if self.adaptive:
            return self._true_depth_adaptive(cam_to_world, actors)
        k = self.intrinsics
        rotate_rows(self._dirs, cam_to_world[:3, :3].astype(np.float32), self._rays[:, 3:])
        self._rays[:, :3] = cam_to_world[:3, 3].astype(np.float32)
        z, normals = self._cast(self._rays, self._rays_t, self._u, self._v, actors)
        cos_inc = np.abs(_dot3(normals, self._rays[:, 3:])) * self._inv_len
        return z.reshape(k.height, k.width), cos_inc.reshape(k.height, k.width)

    def _true_depth_adaptive(
        self, cam_to_world: np.ndarray, actors: list[_PosedActor]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Cast every other pixel; fill 2x2 blocks whose four corners lie on one plane by
        interpolating inverse depth (exact for planes); cast every pixel of the other blocks."""
        k = self.intrinsics
        h, w = k.height, k.width
        hc, wc = h // 2 + 1, w // 2 + 1
        rot = cam_to_world[:3, :3].astype(np.float32)
        origin = cam_to_world[:3, 3].astype(np.float32)
        rotate_rows(self._c_dirs, rot, self._c_rays[:, 3:])
        self._c_rays[:, :3] = origin
        zc, nc = self._cast(self._c_rays, self._c_rays_t, self._c_u, self._c_v, actors)
        cos_c = np.abs(_dot3(nc, self._c_rays[:, 3:])) * self._c_inv_len
        zc = zc.reshape(hc, wc)
        cos_c = cos_c.reshape(hc, wc)
        nc = nc.reshape(hc, wc, 3)
        finite = np.isfinite(zc)
        # plane offset n . X of each hit; equal normals and offsets = one plane
        pts = self._c_rays[:, 3:].reshape(hc, wc, 3) * np.where(finite, zc, 0.0)[..., None]
        off = _dot3(nc, pts + origin)
        n0, o0, f0 = nc[:-1, :-1], off[:-1, :-1], finite[:-1, :-1]
        smooth = np.ones((hc - 1, wc - 1), dtype=bool)
        all_inf = ~f0
        for dy, dx in ((0, 1), (1, 0), (1, 1)):
            ni = nc[dy : hc - 1 + dy, dx : wc - 1 + dx]
            oi = off[dy : hc - 1 + dy, dx : wc - 1 + dx]
            fi = finite[dy : hc - 1 + dy, dx : wc - 1 + dx]
            same = (_dot3(n0, ni) > 0.9999) & (np.abs(oi - o0) < 1e-3)
            smooth &= f0 & fi & same
            all_inf &= ~fi
        smooth |= all_inf
        with np.errstate(divide="ignore"):
            iz = 1.0 / zc
        z = np.empty((h, w), dtype=np.float32)
        with np.errstate(divide="ignore"):
            z[0::2, 0::2] = zc[:-1, :-1]
            z[0::2, 1::2] = 2.0 / (iz[:-1, :-1] + iz[:-1, 1:])
            z[1::2, 0::2] = 2.0 / (iz[:-1, :-1] + iz[1:, :-1])
            z[1::2, 1::2] = 4.0 / (iz[:-1, :-1] + iz[:-1, 1:] + iz[1:, :-1] + iz[1:, 1:])
        cos_inc = np.repeat(np.repeat(cos_c[:-1, :-1], 2, axis=0), 2, axis=1)
        # cast the three non-corner pixels of every block that is not one plane
        by, bx = np.nonzero(~smooth)
        if by.size:
            ys = np.concatenate([2 * by, 2 * by + 1, 2 * by + 1])
            xs = np.concatenate([2 * bx + 1, 2 * bx, 2 * bx + 1])
            idx = ys * w + xs
            rays = np.empty((idx.size, 6), dtype=np.float32)
            rotate_rows(self._dirs[idx], rot, rays[:, 3:])
            rays[:, :3] = origin
            zf, nf = self._cast(rays, o3d.core.Tensor.from_numpy(rays), xs, ys, actors)
            z[ys, xs] = zf
            cos_inc[ys, xs] = np.abs(_dot3(nf, rays[:, 3:])) * self._inv_len[idx]
        return z, cos_inc

    def _posed_actors(self, cam_to_world: np.ndarray, t: float | None) -> list[_PosedActor]:
        """Actors present at t whose bounding box projects into the image, with their pose."""
        if not (self.with_actors and t is not None and self._actors):
            return []
        world_to_cam = np.linalg.inv(cam_to_world)
        out = []
        for actor, sc in self._actors:
            pose = actor.position_at(t)
            if pose is None:
                continue
            ax, ay, ayaw = pose
            c, s = math.cos(ayaw), math.sin(ayaw)
            r_a = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
            t_a = np.array([ax, ay, 0.0])
            box = self._pixel_box(world_to_cam, sc.corners @ r_a.T + t_a)
            if box is not None:
                out.append(_PosedActor(sc, r_a.astype(np.float32), t_a.astype(np.float32), box))
        return out

    def _cast(
        self,
        rays: np.ndarray,
        rays_t: o3d.core.Tensor,
        us: np.ndarray,
        vs: np.ndarray,
        actors: list[_PosedActor],
    ) -> tuple[np.ndarray, np.ndarray]:
        """Cast rays [N, 6] (world frame) at the static scene and the posed actors; (t_hit
        [N], world normals [N, 3]). us, vs: pixel coordinates of each ray, for the actor
        boxes."""
        ans = self._scene.cast_rays(rays_t)
        z = ans["t_hit"].numpy()
        normals = ans["primitive_normals"].numpy()
        if not actors:
            return z, normals
        z = z.copy()
        normals = normals.copy()
        for pa in actors:
            r0, r1, c0, c1 = pa.box
            sel = np.flatnonzero((us >= c0) & (us < c1) & (vs >= r0) & (vs < r1))
            if sel.size == 0:
                continue
            sub = rays[sel]
            local = np.empty_like(sub)
            # world -> actor frame: p_local = R_a^T (p - t_a)
            r_inv = np.ascontiguousarray(pa.rot.T)
            rotate_rows(sub[:, :3] - pa.trans, r_inv, local[:, :3])
            rotate_rows(sub[:, 3:], r_inv, local[:, 3:])
            ans = pa.scene.scene.cast_rays(o3d.core.Tensor.from_numpy(local))
            th = ans["t_hit"].numpy()
            closer = th < z[sel]
            if closer.any():
                hit = sel[closer]
                z[hit] = th[closer]
                nl = ans["primitive_normals"].numpy()[closer]
                nw = np.empty_like(nl)
                rotate_rows(nl, pa.rot, nw)
                normals[hit] = nw
        return z, normals

    def apply_noise(self, z: np.ndarray, cos_inc: np.ndarray) -> np.ndarray:
        """Kinect error model on exact depth (m) -> uint16 mm with 0 = no return."""
        nm = self.noise
        if not nm.enabled:
            with np.errstate(invalid="ignore"):
                ok = (z >= self.min_range_m) & (z <= self.max_range_m)
            return np.rint(np.where(ok, z * 1000.0, 0.0)).astype(np.uint16)
        n = z.size
        shape = z.shape
        fb = nm.focal_full_px * nm.baseline_m
        step = nm.disparity_step_px
        # disparity in steps, noisy, rounded to whole steps; depth back in mm
        with np.errstate(divide="ignore", invalid="ignore"):
            d = np.divide(np.float32(fb / step), z, dtype=np.float32)
            d += self._bank(self._normal_bank, n).reshape(shape) * np.float32(
                nm.sigma_k_per_m * fb / step
            )
            np.rint(d, out=d)
            zn = np.divide(np.float32(1000.0 * fb / step), d, dtype=np.float32)
        # grazing incidence (and isolated holes): kept when cos beats a per-pixel threshold
        keep = cos_inc > self._bank(self._keep_threshold_bank, n).reshape(shape)
        # depth edges: the far pixel of a jump is shadowed / mixed
        keep &= ~(
            self._far_edge_pixels(z, nm.edge_jump)
            & self._bank(self._edge_drop_bank, n).reshape(shape)
        )
        if nm.projector_shadow:
            keep &= ~self._projector_shadow(z)
        with np.errstate(invalid="ignore"):
            keep &= (zn >= 1000.0 * self.min_range_m) & (zn <= 1000.0 * self.max_range_m)
        np.rint(zn, out=zn)
        zn[~keep] = 0
        return zn.astype(np.uint16)

    # ------------------------------------------------------------ internals

    def _bank(self, bank: np.ndarray, n: int) -> np.ndarray:
        off = int(self._rng.integers(0, bank.size - n))
        return bank[off : off + n]

    def _projector_shadow(self, z: np.ndarray) -> np.ndarray:
        """Pixels the projector cannot light. A point at column u lights projector column
        p = u - fx b / z; something nearer to its right (larger u) with a smaller p blocks it."""
        k = self.intrinsics
        with np.errstate(divide="ignore"):
            p = self._u_row - np.float32(k.fx * self.noise.baseline_m) / z
        # smallest p among the pixels to the right of each pixel, per row
        right_min = np.minimum.accumulate(p[:, ::-1], axis=1)[:, ::-1]
        shadow = np.zeros(z.shape, dtype=bool)
        shadow[:, :-1] = p[:, :-1] > right_min[:, 1:] + np.float32(0.25)
        return shadow

    @staticmethod
    def _far_edge_pixels(z: np.ndarray, jump: float) -> np.ndarray:
        """Pixels more than `jump` (relative) farther than a 4-neighbour."""
        edge = np.zeros(z.shape, dtype=bool)
        zj = z * np.float32(1.0 + jump)
        with np.errstate(invalid="ignore"):
            edge[:, :-1] |= z[:, :-1] > zj[:, 1:]
            edge[:, 1:] |= z[:, 1:] > zj[:, :-1]
            edge[:-1, :] |= z[:-1, :] > zj[1:, :]
            edge[1:, :] |= z[1:, :] > zj[:-1, :]
        return edge

    def _pixel_box(
        self, world_to_cam: np.ndarray, corners_w: np.ndarray
    ) -> tuple[int, int, int, int] | None:
        k = self.intrinsics
        pc = corners_w @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]
        if (pc[:, 2] <= 1e-3).all():
            return None
        if (pc[:, 2] <= 1e-3).any():
            # straddles the camera plane: cast everything (one past the edge: the coarse grid
            # of the adaptive mode has samples there)
            return 0, k.height + 1, 0, k.width + 1
        u = k.fx * pc[:, 0] / pc[:, 2] + k.cx
        v = k.fy * pc[:, 1] / pc[:, 2] + k.cy
        c0, c1 = max(0, math.floor(u.min())), min(k.width + 1, math.ceil(u.max()) + 1)
        r0, r1 = max(0, math.floor(v.min())), min(k.height + 1, math.ceil(v.max()) + 1)
        if c0 >= c1 or r0 >= r1:
            return None
        return r0, r1, c0, c1


def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product over the last axis (size 3); faster than einsum here."""
    out = a[..., 0] * b[..., 0]
    out += a[..., 1] * b[..., 1]
    out += a[..., 2] * b[..., 2]
    return out
