"""PNG report of a mission: map, patches, planned and driven paths, stops, start and goal."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from common.gridmap import FREE, OCCUPIED, GridMap
from evaluation.demo.score import MissionScore, Recording

SCALE = 4  # pixels per cell


def draw(base: GridMap, final: GridMap | None, rec: Recording, sc: MissionScore, out: Path) -> Path:
    occ = base.occ
    img: np.ndarray = np.full((*occ.shape, 3), 150, np.uint8)
    img[occ == FREE] = (255, 255, 255)
    img[occ == OCCUPIED] = (40, 40, 40)
    if final is not None and final.shape == base.shape:
        img[(final.occ == OCCUPIED) & (occ != OCCUPIED)] = (40, 40, 220)  # patches: red
    img = cv2.resize(
        np.flipud(img), None, fx=SCALE, fy=SCALE, interpolation=cv2.INTER_NEAREST
    ).astype(np.uint8, copy=False)
    h = img.shape[0]

    def px(x: float, y: float) -> tuple[int, int]:
        ix = (x - base.origin_xy_m[0]) / base.resolution_m * SCALE
        iy = (y - base.origin_xy_m[1]) / base.resolution_m * SCALE
        return round(ix), round(h - iy)

    ok_paths = [p for _, p in rec.path if p["status"] == "OK" and p["waypoints"]]
    for i, p in enumerate(ok_paths):
        colour = (220, 120, 0) if i == 0 else (0, 150, 255)  # first plan blue, re-plans orange
        pts = np.array([px(x, y) for x, y in p["waypoints"]], np.int32)
        cv2.polylines(img, [pts], False, colour, 2, cv2.LINE_AA)
    if rec.truth:
        pts = np.array([px(s["x"], s["y"]) for _, s in rec.truth[::5]], np.int32)
        cv2.polylines(img, [pts], False, (0, 170, 0), 2, cv2.LINE_AA)  # driven: green
        cv2.circle(img, px(rec.truth[0][1]["x"], rec.truth[0][1]["y"]), 6, (0, 170, 0), -1)
    for x, y in sc.stop_points:
        cv2.drawMarker(img, px(x, y), (200, 0, 200), cv2.MARKER_TILTED_CROSS, 14, 2)
    for _, hit in rec.collision:
        cv2.drawMarker(img, px(hit["x"], hit["y"]), (0, 0, 255), cv2.MARKER_STAR, 18, 2)
    if rec.goal:
        g = rec.goal[-1][1]
        cv2.drawMarker(img, px(g["x"], g["y"]), (0, 0, 200), cv2.MARKER_CROSS, 18, 3)
    lines = [
        f"{sc.outcome}: {sc.time_s:.1f} s, driven {sc.distance_m:.2f} m (plan {sc.path_length_m:.2f} m), "
        f"goal error {sc.final_error_m * 100:.1f} cm",
        f"stops {sc.stops}, re-plans {sc.replans}, map version {sc.map_versions}, collisions {sc.collisions}"
        f"{f' (+{sc.walked_into} walked into)' if sc.walked_into else ''}, "
        f"localisation RMS {sc.loc_rms_m * 100:.1f} cm / {sc.loc_rms_deg:.1f} deg",
        "blue: plan, orange: re-plans, green: driven, magenta x: stops, red cells: patches",
    ]
    for note in rec.notes:  # "<path>: unfinished ...": the file name is enough on the image
        file, _, why = note.partition(": ")
        lines.append(f"recording {Path(file).name}: {why}")
    band = np.full((22 * len(lines) + 10, img.shape[1], 3), 255, np.uint8)
    for i, text in enumerate(lines):
        cv2.putText(
            band, text, (8, 22 * (i + 1)), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), np.vstack([img, band]))
    return out
