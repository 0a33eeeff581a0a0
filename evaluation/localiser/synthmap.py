"""A synthetic rooms-and-corridor map of about 80 m², like the thesis' test site.

10 m x 8 m outside, 0.05 m cells: a 1.4 m corridor along x, three rooms below it and two
above, doors at different offsets, and furniture placed asymmetrically so that the site has
no symmetry a range sensor could not tell apart.
"""

from __future__ import annotations

import numpy as np

from common.gridmap import FREE, OCCUPIED, UNKNOWN, GridMap

# a tour of rooms_and_corridor (m): along the corridor, into three rooms and back
ROUTE = [
    (0.8, 4.1),
    (9.0, 4.1),
    (8.85, 4.1),
    (8.85, 2.0),
    (8.85, 4.1),
    (6.45, 4.1),
    (6.45, 6.8),
    (6.45, 4.1),
    (1.45, 4.1),
    (1.45, 2.0),
]


def rooms_and_corridor(resolution_m: float = 0.05) -> GridMap:
    w_m, h_m = 10.0, 8.0
    margin = 0.2  # unknown border outside the outer walls
    res = resolution_m
    h = round((h_m + 2 * margin) / res)
    w = round((w_m + 2 * margin) / res)
    occ = np.full((h, w), UNKNOWN, np.int8)

    def cells(x0: float, y0: float, x1: float, y1: float) -> tuple[slice, slice]:
        return (
            slice(round((y0 + margin) / res), round((y1 + margin) / res)),
            slice(round((x0 + margin) / res), round((x1 + margin) / res)),
        )

    def fill(x0: float, y0: float, x1: float, y1: float, v: int) -> None:
        occ[cells(x0, y0, x1, y1)] = v

    t = 0.1  # wall thickness
    fill(0, 0, w_m, h_m, FREE)
    for x0, y0, x1, y1 in (  # outer walls
        (0, 0, w_m, t),
        (0, h_m - t, w_m, h_m),
        (0, 0, t, h_m),
        (w_m - t, 0, w_m, h_m),
    ):
        fill(x0, y0, x1, y1, OCCUPIED)
    c0, c1 = 3.4, 4.8  # corridor between these y
    fill(0, c0 - t / 2, w_m, c0 + t / 2, OCCUPIED)
    fill(0, c1 - t / 2, w_m, c1 + t / 2, OCCUPIED)
    for x in (3.0, 7.0):  # walls between the lower rooms
        fill(x - t / 2, 0, x + t / 2, c0, OCCUPIED)
    fill(4.5 - t / 2, c1, 4.5 + t / 2, h_m, OCCUPIED)  # between the upper rooms
    for x0, x1, y in (
        (1.0, 1.9, c0),
        (4.6, 5.5, c0),
        (8.4, 9.3, c0),
        (2.7, 3.6, c1),
        (6.0, 6.9, c1),
    ):
        fill(x0, y - t, x1, y + t, FREE)  # doors 0.9 m
    for x0, y0, x1, y1 in (  # furniture
        (0.1, 0.1, 1.3, 0.7),  # bed-like block, lower-left room
        (4.0, 1.2, 5.2, 2.0),  # table, middle lower room
        (6.2, 0.1, 6.9, 1.0),  # cabinet
        (7.1, 2.6, 7.6, 3.35),  # shelf by the door of the lower-right room
        (0.1, 6.4, 1.6, 7.9),  # desk, upper-left room
        (2.8, 5.6, 3.3, 6.1),  # chair
        (7.6, 5.8, 9.9, 6.4),  # long bench, upper-right room
        (5.2, 7.3, 5.8, 7.9),  # cupboard
        (9.4, c0 + 0.05, 9.9, c0 + 0.45),  # box at the corridor's end
    ):
        fill(x0, y0, x1, y1, OCCUPIED)
    return GridMap(occ, res, (-margin, -margin))
