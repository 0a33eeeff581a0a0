"""World files: load and validate, build the triangle mesh and the ground-truth maps.

A world file (YAML, `worlds/*.yaml`, schema `schemas/world.schema.json`) describes the floor
outline, walls with doorways, furniture and scripted actors, in metres in the world frame
(x, y on the floor, z up). Errors name the file, the line (from the YAML node marks) and the
field path: `w.yaml:11: actors[2].path[1] must have at least 2 items, got 1`.

Two grids come from a world, both `common.gridmap.GridMap`, both for evaluators only:
- `obstacle_map`: physical free space: inside the floor outline and not under anything with a
  part between the floor and the robot height + margin (a table top at 0.72 m is free, its legs
  are not). Outside the outline is OCCUPIED.
- `ground_truth_map`: where the robot's rotation centre can be: `obstacle_map` eroded by the
  robot radius and reduced to the largest connected region, as the thesis' global map (floor
  minus 0.27 m around obstacles, largest cluster). FREE = reachable, OCCUPIED otherwise.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import fastjsonschema
import numpy as np
import yaml

from common.errors import ConfigError
from common.fleet import RESERVED
from common.gridmap import FREE, OCCUPIED, GridMap
from common.o3d import o3d
from common.paths import ROOT
from services.sim.actors import Actor, AppearingBox, Person

if TYPE_CHECKING:
    import jsonschema
from services.sim.world_geometry import (
    Solid,
    horizontal_polygon_mesh,
    points_in_polygon,
    solid_mesh,
    wall_piece,
)

SCHEMA_PATH = ROOT / "schemas" / "world.schema.json"
WORLDS_DIR = ROOT / "worlds"

ROBOT_HEIGHT_M = 0.28
HEIGHT_MARGIN_M = 0.05
ROBOT_RADIUS_M = 0.27
LIST_KEYS = ("walls", "doorways", "furniture", "actors")
MAX_VALUE = 1e5  # any number in a world file (m, s, deg)
MAX_WORLD_SIZE_M = 200.0  # across the outline and every solid; the truth grids are 5 cm cells


class WorldError(ConfigError):
    """A world file that cannot be used; the message names the file and the line or field."""


@dataclass(frozen=True)
class Doorway:
    name: str
    at: tuple[float, float]
    width: float
    lintel_height: float | None = None


@dataclass(frozen=True)
class World:
    name: str
    source: Path | None
    outline: np.ndarray  # [N, 2] floor polygon (m)
    solids: tuple[Solid, ...]  # static geometry: wall pieces and furniture
    actors: tuple[Actor, ...] = ()
    doorways: tuple[Doorway, ...] = ()
    ceiling_height: float | None = None
    scan_path: np.ndarray | None = None
    start_pose: tuple[float, float, float] | None = None  # x, y, theta (rad)
    # a fleet: (name, start pose x, y, theta rad) of each robot; () = one robot at start_pose
    robots: tuple[tuple[str, tuple[float, float, float]], ...] = ()
    _mesh_cache: dict[str, o3d.geometry.TriangleMesh] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the floor outline and every solid."""
        pts = [self.outline] + [s.footprint() for s in self.solids]
        allp = np.vstack(pts)
        return (
            float(allp[:, 0].min()),
            float(allp[:, 1].min()),
            float(allp[:, 0].max()),
            float(allp[:, 1].max()),
        )

    def actor_solids(self, t: float) -> list[Solid]:
        """Actors present at time t (s), posed in the world frame."""
        out = []
        for a in self.actors:
            s = a.solid_at(t)
            if s is not None:
                out.append(s)
        return out

    def solids_at(self, t: float | None) -> list[Solid]:
        """Static solids plus, when t is given, the actors present at t."""
        return list(self.solids) + ([] if t is None else self.actor_solids(t))

    def floor_area_m2(self) -> float:
        x, y = self.outline[:, 0], self.outline[:, 1]
        return abs(0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))

    def static_mesh(self) -> o3d.geometry.TriangleMesh:
        """Floor, optional ceiling, walls and furniture as one mesh (built once, shared)."""
        m = self._mesh_cache.get("static")
        if m is None:
            m = horizontal_polygon_mesh(self.outline, 0.0, up=True)
            if self.ceiling_height is not None:
                m += horizontal_polygon_mesh(self.outline, self.ceiling_height, up=False)
            for s in self.solids:
                m += solid_mesh(s)
            m.compute_triangle_normals()
            self._mesh_cache["static"] = m
        return m

    def actor_meshes(self, t: float) -> list[o3d.geometry.TriangleMesh]:
        return [solid_mesh(s) for s in self.actor_solids(t)]


# ---------------------------------------------------------------- loading


@lru_cache(maxsize=1)
def _schema() -> dict[str, Any]:
    schema: dict[str, Any] = json.loads(SCHEMA_PATH.read_text())
    return schema


@lru_cache(maxsize=1)
def _fast_check() -> Any:
    """A valid world passes fastjsonschema's compiled check (jsonschema's import alone costs
    the simulator's start 0.3-0.6 s); no defaults are filled in."""
    return fastjsonschema.compile(_schema(), use_default=False)


@lru_cache(maxsize=1)
def _validator() -> Any:
    """jsonschema for a world that failed the fast check: its error tree locates a hand-written
    mistake."""
    import jsonschema

    schema = _schema()
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)


def _node_at(node: yaml.Node | None, path: list[Any]) -> yaml.Node | None:
    """The deepest YAML node along a field path (keys and list indices)."""
    for part in path:
        if isinstance(node, yaml.MappingNode):
            nxt = next((v for k, v in node.value if k.value == part), None)
        elif isinstance(node, yaml.SequenceNode) and isinstance(part, int):
            nxt = node.value[part] if part < len(node.value) else None
        else:
            nxt = None
        if nxt is None:
            break
        node = nxt
    return node


def _where(src: Path, root: yaml.Node | None, path: list[Any]) -> str:
    node = _node_at(root, path)
    line = str(node.start_mark.line + 1) if node is not None else "?"
    return f"{src}:{line}"


def _field(path: list[Any]) -> str:
    out = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in path).lstrip(".")
    return out or "(top level)"


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


_TYPE_NAMES = {"object": "a mapping", "array": "a list", "string": "text", "boolean": "true/false"}
_BOUNDS = {"minimum": ">=", "exclusiveMinimum": ">", "maximum": "<=", "exclusiveMaximum": "<"}


def _what(e: jsonschema.ValidationError, path: list[Any]) -> tuple[list[Any], str]:
    """(place, what is wrong there) of one validation error at `path`."""
    rule, want, got, here = e.validator, e.validator_value, e.instance, _field(path)
    if rule == "type":
        kinds = want if isinstance(want, list) else [want]
        names = " or ".join(_TYPE_NAMES.get(k, f"a {k}") for k in kinds)
        msg = f"{here} must be {names}, got {got!r}"
        if isinstance(got, str) and _is_float(got):
            msg += f" (YAML reads {got!r} as text; write a dot and a signed exponent, e.g. 1.0e+9)"
        return path, msg
    if rule == "required":
        missing = [k for k in want if k not in got]
        return [*path, missing[0]], f"{_field([*path, missing[0]])} is required"
    if rule == "additionalProperties":
        allowed = sorted(e.schema.get("properties", {}))
        extra = sorted(str(k) for k in got if k not in allowed)
        where = [*path, extra[0]]
        return where, f"{_field(where)}: unknown field (expected one of {', '.join(allowed)})"
    if rule == "enum":
        return path, f"{here} must be one of {', '.join(map(repr, want))}, got {got!r}"
    if rule in ("minItems", "maxItems"):
        bound = "at least" if rule == "minItems" else "at most"
        return path, f"{here} must have {bound} {want} items, got {len(got)}"
    if rule in _BOUNDS:
        return path, f"{here} must be {_BOUNDS[rule]} {want}, got {got!r}"
    if rule == "minLength":
        return path, f"{here} must not be empty"
    if (
        rule in ("anyOf", "oneOf")
        and e.context
        and all(c.validator == "required" for c in e.context)
    ):
        names = " or ".join(repr(k) for c in e.context for k in c.validator_value)
        return path, f"{here} needs {names}"
    return path, f"{here}: {e.message}"


def _validate(data: Any, src: Path, root: yaml.Node | None) -> None:
    """Raise the most relevant schema error with the file, its line and the field path."""
    try:
        _fast_check()(data)
        return
    except fastjsonschema.JsonSchemaException:
        pass  # jsonschema, the reference, says where and what
    import jsonschema

    error = jsonschema.exceptions.best_match(_validator().iter_errors(data))
    if error is None:
        return
    path, msg = _what(error, list(error.absolute_path))
    raise WorldError(f"{_where(src, root, path)}: {msg}")


def _check_numbers(node: Any, src: Path, root: yaml.Node | None, path: list[Any]) -> None:
    """Every number finite and within +-MAX_VALUE (the schema lets NaN and 1e300 through)."""
    if isinstance(node, dict):
        for k, v in node.items():
            _check_numbers(v, src, root, [*path, k])
    elif isinstance(node, list):
        for i, v in enumerate(node):
            _check_numbers(v, src, root, [*path, i])
    elif isinstance(node, float) and not (math.isfinite(node) and abs(node) <= MAX_VALUE):
        raise WorldError(
            f"{_where(src, root, path)}: {_field(path)} must be a finite number within "
            f"+-{MAX_VALUE:.0e}, got {node}"
        )
    elif isinstance(node, int) and not isinstance(node, bool) and abs(node) > MAX_VALUE:
        raise WorldError(
            f"{_where(src, root, path)}: {_field(path)} must be within +-{MAX_VALUE:.0e}, "
            f"got {node}"
        )


def _read_file(path: Path, depth: int = 0) -> dict[str, Any]:
    """Parse, validate and resolve `base:` of one world file into a plain dict."""
    if depth > 8:
        raise WorldError(f"{path}: 'base' chain too deep (a cycle?)")
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise WorldError(f"{path}: no such world file") from None
    except OSError as e:
        raise WorldError(f"{path}: cannot read world file: {e}") from None
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
        data = yaml.safe_load(text)
    except RecursionError:
        raise WorldError(f"{path}: not valid YAML: nested too deeply") from None
    except yaml.reader.ReaderError as e:
        raise WorldError(f"{path}: not valid YAML: {e.reason} at byte {e.position}") from None
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark
        line = mark.line + 1 if mark is not None else "?"
        ctx = ""
        if e.context and e.context_mark is not None:
            ctx = f" ({e.context} at line {e.context_mark.line + 1})"
        raise WorldError(f"{path}:{line}: not valid YAML: {e.problem}{ctx}") from None
    if not isinstance(data, dict):
        raise WorldError(f"{path}:1: a world file must be a mapping with 'floor', 'walls', ...")
    _validate(data, path, root)
    _check_numbers(data, path, root, [])
    if "base" in data:
        base = _read_file((path.parent / data["base"]).resolve(), depth + 1)
        for k, v in data.items():
            if k in LIST_KEYS:
                base[k] = base.get(k, []) + v
            elif k != "base":
                base[k] = v
        data = base
    return data


def load_world(path: str | os.PathLike[str]) -> World:
    """Read a world file (YAML); a bare name like 'default' is looked up in `worlds/`."""
    p = Path(path)
    if not p.suffix and not p.exists():
        p = WORLDS_DIR / f"{p.name}.yaml"
    data = _read_file(p.resolve() if p.exists() else p)
    return build_world(data, p)


def build_world(data: dict[str, Any], src: Path | None = None) -> World:
    """Turn a validated world dict into a World (walls cut by doorways, tables into legs)."""
    src_s = str(src) if src is not None else "<world>"
    outline = np.asarray(data["floor"]["outline"], dtype=float)
    doorways = tuple(
        Doorway(
            d.get("name", f"doorway{i}"),
            (float(d["at"][0]), float(d["at"][1])),
            float(d["width"]),
            d.get("lintel_height"),
        )
        for i, d in enumerate(data.get("doorways", []))
    )
    used = [False] * len(doorways)
    solids: list[Solid] = []
    for wi, w in enumerate(data.get("walls", [])):
        pts = np.asarray(w["points"], dtype=float)
        if w.get("closed", False):
            pts = np.vstack([pts, pts[:1]])
        th = float(w.get("thickness", 0.1))
        h = float(w.get("height", 2.5))
        name = w.get("name", f"wall{wi}")
        for si in range(len(pts) - 1):
            solids += _cut_wall(f"{name}.{si}", pts[si], pts[si + 1], th, h, doorways, used)
    for i, ok in enumerate(used):
        if not ok:
            d = doorways[i]
            raise WorldError(f"{src_s}: doorways[{i}] ({d.name}) at {list(d.at)} lies on no wall")
    for fi, f in enumerate(data.get("furniture", [])):
        solids += _furniture(f, f.get("name", f"{f['type']}{fi}"))
    actors: list[Actor] = []
    for ai, a in enumerate(data.get("actors", [])):
        name = a.get("name", f"{a['type']}{ai}")
        if a["type"] == "person":
            actors.append(
                Person(
                    name,
                    np.asarray(a["path"], dtype=float),
                    float(a["speed"]),
                    float(a.get("start_time", 0.0)),
                    bool(a.get("loop", False)),
                    a.get("before_start", "wait"),
                    a.get("after_end", "stay"),
                    float(a.get("radius", 0.22)),
                    float(a.get("height", 1.7)),
                )
            )
        else:
            actors.append(
                AppearingBox(
                    name,
                    (float(a["center"][0]), float(a["center"][1])),
                    (float(a["size"][0]), float(a["size"][1]), float(a["size"][2])),
                    float(a["appear_time"]),
                    math.radians(a.get("yaw_deg", 0.0)),
                    float(a.get("disappear_time", math.inf)),
                )
            )
    sp = data.get("start_pose")
    robots: list[tuple[str, tuple[float, float, float]]] = []
    for ri, r in enumerate(data.get("robots", [])):
        if r["name"] in RESERVED or r["name"] in (n for n, _ in robots):
            raise WorldError(f"{src_s}: robots[{ri}].name {r['name']!r} is taken")
        p = r["start_pose"]
        robots.append((str(r["name"]), (float(p[0]), float(p[1]), math.radians(p[2]))))
    world = World(
        name=data.get("name", src.stem if src is not None else "world"),
        source=src,
        outline=outline,
        solids=tuple(solids),
        actors=tuple(actors),
        doorways=doorways,
        ceiling_height=data["floor"].get("ceiling_height"),
        scan_path=np.asarray(data["scan_path"], float) if "scan_path" in data else None,
        start_pose=(float(sp[0]), float(sp[1]), math.radians(sp[2])) if sp else None,
        robots=tuple(robots),
    )
    xmin, ymin, xmax, ymax = world.bounds()
    if max(xmax - xmin, ymax - ymin) > MAX_WORLD_SIZE_M:
        raise WorldError(
            f"{src_s}: the world spans {xmax - xmin:.0f} x {ymax - ymin:.0f} m; at most "
            f"{MAX_WORLD_SIZE_M:.0f} m across"
        )
    return world


def _cut_wall(
    name: str,
    p0: np.ndarray,
    p1: np.ndarray,
    th: float,
    h: float,
    doorways: tuple[Doorway, ...],
    used: list[bool],
) -> list[Solid]:
    d = p1 - p0
    length = float(np.hypot(*d))
    if length < 1e-9:
        return []
    u = d / length
    gaps: list[tuple[float, float, float | None]] = []
    for i, door in enumerate(doorways):
        rel = np.asarray(door.at) - p0
        s = float(rel @ u)
        off = abs(float(rel[0] * u[1] - rel[1] * u[0]))
        if off <= th / 2 + 1e-6 and -1e-6 <= s <= length + 1e-6:
            gaps.append(
                (max(0.0, s - door.width / 2), min(length, s + door.width / 2), door.lintel_height)
            )
            used[i] = True
    gaps.sort()
    out: list[Solid] = []
    s0 = 0.0
    pieces: list[tuple[float, float]] = []
    for a, b, _ in gaps:
        if a > s0:
            pieces.append((s0, a))
        s0 = max(s0, b)
    if s0 < length:
        pieces.append((s0, length))
    for k, (a, b) in enumerate(pieces):
        # extend only at the wall's own ends (corner joints), never into a doorway
        ea = th / 2 if a == 0.0 else 0.0
        eb = th / 2 if b == length else 0.0
        out.append(wall_piece(f"{name}.{k}", p0 + (a - ea) * u, p0 + (b + eb) * u, th, 0.0, h))
    for k, (a, b, lintel) in enumerate(gaps):
        if lintel is not None and lintel < h:
            out.append(wall_piece(f"{name}.lintel{k}", p0 + a * u, p0 + b * u, th, lintel, h))
    return out


def _furniture(f: dict[str, Any], name: str) -> list[Solid]:
    cx, cy = float(f["center"][0]), float(f["center"][1])
    yaw = math.radians(f.get("yaw_deg", 0.0))
    if f["type"] == "box":
        z0 = float(f.get("z", 0.0))
        sx, sy, sz = (float(v) for v in f["size"])
        return [Solid("box", name, "furniture", cx, cy, z0, z0 + sz, sx=sx, sy=sy, yaw=yaw)]
    if f["type"] == "cylinder":
        z0 = float(f.get("z", 0.0))
        return [
            Solid(
                "cylinder",
                name,
                "furniture",
                cx,
                cy,
                z0,
                z0 + float(f["height"]),
                radius=float(f["radius"]),
            )
        ]
    # table: a top and four legs at the corners
    sx, sy = float(f["size"][0]), float(f["size"][1])
    top_h = float(f["height"])
    top_t = float(f.get("top_thickness", 0.03))
    leg = float(f.get("leg_size", 0.05))
    out = [
        Solid(
            "box", f"{name}.top", "furniture", cx, cy, top_h - top_t, top_h, sx=sx, sy=sy, yaw=yaw
        )
    ]
    c, s = math.cos(yaw), math.sin(yaw)
    for k, (lx, ly) in enumerate([(-1, -1), (1, -1), (1, 1), (-1, 1)]):
        ox, oy = lx * (sx - leg) / 2, ly * (sy - leg) / 2
        out.append(
            Solid(
                "box",
                f"{name}.leg{k}",
                "furniture",
                cx + c * ox - s * oy,
                cy + s * ox + c * oy,
                0.0,
                top_h - top_t,
                sx=leg,
                sy=leg,
                yaw=yaw,
            )
        )
    return out


# ---------------------------------------------------------------- ground-truth grids


def obstacle_map(
    world: World,
    resolution_m: float = 0.05,
    t: float | None = None,
    clearance_m: float = ROBOT_HEIGHT_M + HEIGHT_MARGIN_M,
) -> GridMap:
    """Physical free space: FREE inside the outline where nothing has a part between the floor
    and `clearance_m`; OCCUPIED elsewhere. Actors present at t are included when t is given."""
    xmin, ymin, xmax, ymax = world.bounds()
    pad = 2 * resolution_m
    ox, oy = xmin - pad, ymin - pad
    w = math.ceil((xmax - xmin + 2 * pad) / resolution_m)
    h = math.ceil((ymax - ymin + 2 * pad) / resolution_m)
    xs = ox + (np.arange(w) + 0.5) * resolution_m
    ys = oy + (np.arange(h) + 0.5) * resolution_m
    centres = np.stack(np.meshgrid(xs, ys), axis=-1)
    blocked = ~points_in_polygon(centres, world.outline)
    for s in world.solids_at(t):
        if not s.overlaps_height(0.0, clearance_m):
            continue
        # grow by half a cell so every cell the solid overlaps is marked, not only centres
        if s.kind == "box":
            grown = Solid(
                "box",
                s.name,
                s.group,
                s.cx,
                s.cy,
                s.z0,
                s.z1,
                sx=s.sx + resolution_m,
                sy=s.sy + resolution_m,
                yaw=s.yaw,
            )
        else:
            grown = Solid(
                "cylinder",
                s.name,
                s.group,
                s.cx,
                s.cy,
                s.z0,
                s.z1,
                radius=s.radius + resolution_m / 2,
            )
        fp = grown.footprint()
        i0 = max(0, int((fp[:, 0].min() - ox) / resolution_m))
        i1 = min(w, int((fp[:, 0].max() - ox) / resolution_m) + 2)
        j0 = max(0, int((fp[:, 1].min() - oy) / resolution_m))
        j1 = min(h, int((fp[:, 1].max() - oy) / resolution_m) + 2)
        if i0 >= i1 or j0 >= j1:
            continue
        blocked[j0:j1, i0:i1] |= points_in_polygon(centres[j0:j1, i0:i1], fp)
    occ = np.where(blocked, OCCUPIED, FREE).astype(np.int8)
    return GridMap(occ, resolution_m, (ox, oy))


def ground_truth_map(
    world: World,
    resolution_m: float = 0.05,
    robot_radius_m: float = ROBOT_RADIUS_M,
    t: float | None = None,
    clearance_m: float = ROBOT_HEIGHT_M + HEIGHT_MARGIN_M,
    keep_largest: bool = True,
) -> GridMap:
    """Cells the robot's rotation centre can reach (FREE), everything else OCCUPIED.

    A robot of radius `robot_radius_m` fits where `obstacle_map` is free for that radius around
    it; with `keep_largest`, only the largest 8-connected region is kept (islands the robot
    cannot drive to are dropped, as the thesis' Euclidean clustering does).
    """
    obs = obstacle_map(world, resolution_m, t, clearance_m)
    nav = np.array(obs.navigable(robot_radius_m))
    if keep_largest and nav.any():
        from scipy import ndimage  # the simulator's run never needs it: its start-up pays none

        labels, _n = ndimage.label(nav, structure=np.ones((3, 3), bool))
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        nav = labels == int(np.argmax(sizes))
    occ = np.where(nav, FREE, OCCUPIED).astype(np.int8)
    return GridMap(occ, resolution_m, obs.origin_xy_m)


def list_worlds() -> list[Path]:
    return sorted(WORLDS_DIR.glob("*.yaml"))
