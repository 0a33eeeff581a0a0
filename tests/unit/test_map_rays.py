"""A scan's map carved and filled by a ray-cast grid of the same sensor (services/map_store/rays)."""

from __future__ import annotations

import numpy as np
import pytest

from common.gridmap import FREE, OCCUPIED, UNKNOWN, GridMap
from services.map_store.pipeline import BuildConfig, build_map
from services.map_store.rays import carve, fuse

CFG = BuildConfig(align_walls=0)
TRAIL = (1.0, 1.0)  # where a person walked: in the volume, seen through by the rays
BOX = (3.0, 3.0)  # a real box: in both
LOW = (2.0, 0.6)  # a low object only the rays hit
HOLE = (1.2, 3.0)  # floor the volume lost, 0.6 m square; the rays saw it free
UNSEEN = (3.0, 1.0)  # floor only the volume has, 0.6 m square the rays never saw


def _column(cx: float, cy: float, half_m: float, rng: np.random.Generator) -> np.ndarray:
    """Points on the sides of a box `half_m` wide round (cx, cy), 0.05..0.45 m high."""
    s = np.linspace(-half_m, half_m, 12)
    z = np.linspace(0.06, 0.45, 14)
    sides = []
    for u in s:
        for v in (-half_m, half_m):
            sides += [(cx + u, cy + v, h) for h in z] + [(cx + v, cy + u, h) for h in z]
    return np.asarray(sides) + rng.normal(0, 0.003, (len(sides), 3))


@pytest.fixture(scope="module")
def scan() -> np.ndarray:
    rng = np.random.default_rng(0)
    g = np.arange(0.0, 4.0, 0.02)
    x, y = np.meshgrid(g, g)
    floor = np.column_stack([x.ravel(), y.ravel(), rng.normal(0, 0.003, x.size)])
    in_hole = (np.abs(floor[:, 0] - HOLE[0]) < 0.3) & (np.abs(floor[:, 1] - HOLE[1]) < 0.3)
    return np.vstack([floor[~in_hole], _column(*TRAIL, 0.2, rng), _column(*BOX, 0.2, rng)])


@pytest.fixture(scope="module")
def rays() -> GridMap:
    """What the mapper's beams saw: free over the whole floor but the box and the low object."""
    occ = np.full((90, 90), UNKNOWN, np.int8)  # 4.5 m square from -0.25 m
    occ[5:85, 5:85] = FREE
    grid = GridMap(occ, 0.05, (-0.25, -0.25))
    for (cx, cy), half, state in (
        (BOX, 0.2, OCCUPIED),
        (LOW, 0.05, OCCUPIED),
        (UNSEEN, 0.3, UNKNOWN),
    ):
        ix0, iy0 = grid.world_to_cell(cx - half, cy - half)
        ix1, iy1 = grid.world_to_cell(cx + half, cy + half)
        occ[iy0 : iy1 + 1, ix0 : ix1 + 1] = state
    return grid


def _side(xy: tuple[float, float]) -> tuple[float, float]:
    return xy[0] + 0.2, xy[1]


def _cell(grid: GridMap, t: np.ndarray, x: float, y: float) -> int:
    """State of the map cell under scan point (x, y)."""
    mx, my = (t @ np.array([x, y, 0.0, 1.0]))[:2]
    ix, iy = grid.world_to_cell(mx, my)
    return int(grid.occ[iy, ix])


def test_without_the_rays_the_trail_is_an_obstacle_and_the_hole_unknown(scan):
    r = build_map(scan, CFG, up=np.array([0.0, 0.0, 1.0]))
    assert _cell(r.grid, r.transform, *_side(TRAIL)) == OCCUPIED
    assert _cell(r.grid, r.transform, *_side(BOX)) == OCCUPIED
    assert _cell(r.grid, r.transform, *HOLE) == UNKNOWN
    assert _cell(r.grid, r.transform, *LOW) == FREE
    assert _cell(r.grid, r.transform, *UNSEEN) == FREE


def test_the_rays_carve_the_trail_keep_the_box_add_their_hits_and_say_where_is_floor(scan, rays):
    r = build_map(scan, CFG, up=np.array([0.0, 0.0, 1.0]), rays=rays)
    nav = r.grid.navigable(0.27)
    mx, my = (r.transform @ np.array([*TRAIL, 0.0, 1.0]))[:2]
    ix, iy = r.grid.world_to_cell(mx, my)
    assert nav[iy, ix], "the trail's cell is navigable once carved"
    assert _cell(r.grid, r.transform, *_side(BOX)) == OCCUPIED
    assert _cell(r.grid, r.transform, *LOW) == OCCUPIED
    assert _cell(r.grid, r.transform, *HOLE) == FREE
    assert _cell(r.grid, r.transform, *UNSEEN) == UNKNOWN  # floor only the volume saw
    steps = [s.name for s in r.steps]
    assert steps.index("carve") < steps.index("overlap") and steps[-1] == "fuse"


def test_carve_and_fuse_look_cells_up_through_the_transform(rays):
    shift = np.eye(4)
    shift[:2, 3] = (-10.0, 0.0)  # map frame = rays frame + 10 m in x
    pts = np.array([[11.0, 1.0, 0.2], [13.0, 3.0, 0.2], [50.0, 50.0, 0.2]])
    assert carve(pts, shift, rays).tolist() == [True, False, False]
    blank = GridMap(np.full((20, 20), UNKNOWN, np.int8), 0.05, (12.5, 2.5))
    fused, hit, clear, unseen = fuse(blank, shift, rays)
    assert hit > 0 and clear > 0 and hit + clear == 400 and unseen == 0
    assert fused.occ[10, 10] == OCCUPIED and fused.occ[0, 0] == FREE  # the box; floor
    assert rays.lookup(rays.occ, np.array([[-9.0, -9.0]]), UNKNOWN).tolist() == [UNKNOWN]


def test_a_missing_occupancy_grid_is_refused_by_name(tmp_path):
    from services.map_store.build_cli import load_occupancy

    with pytest.raises(ValueError, match=r"--occupancy: .*nope"):
        load_occupancy(tmp_path / "nope")
