"""The paper's two rooms drawn from its words, and the ``make_worlds`` tool that writes them.

Both are 20 m x 15 m (200 x 150 cells of 0.1 m; the paper: "15 meters by 20 meters",
"150x200 cells") with 0.2 m walls on the perimeter.
- lab: "a laboratory with some desks and chairs inside".
- hospital: "a corridor and some neighboring rooms containing two beds or one bed and one
  table or only one table", rooms opening on the corridor through 1 m doorways.
Rectangles are (x0, y0, x1, y1) in metres; a cell is an obstacle when its centre lies inside.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.world import World, bundled_world_path, save_world

Rect = tuple[float, float, float, float]
WIDTH_M, HEIGHT_M, RESOLUTION, WALL = 20.0, 15.0, 0.1, 0.2

DESK = (1.6, 0.8)
CHAIR = (0.5, 0.5)
BED = (0.9, 2.0)
TABLE = (1.2, 0.8)


def _box(x: float, y: float, size: tuple[float, float]) -> Rect:
    return (x, y, x + size[0], y + size[1])


def perimeter() -> list[Rect]:
    """The four outer walls."""
    return [(0.0, 0.0, WIDTH_M, WALL), (0.0, HEIGHT_M - WALL, WIDTH_M, HEIGHT_M),
            (0.0, 0.0, WALL, HEIGHT_M), (WIDTH_M - WALL, 0.0, WIDTH_M, HEIGHT_M)]


def lab_rects() -> list[Rect]:
    """Desks in rows with a chair at each, a meeting table, a bench and cabinets."""
    rects = perimeter()
    for x in (1.5, 4.7, 7.9, 11.1, 14.3):           # front row of desks, chairs behind them
        rects += [_box(x, 1.8, DESK), _box(x + 0.55, 2.95, CHAIR)]
    for x in (1.5, 4.7, 11.1, 14.3):                # second row (a gap in the middle)
        rects += [_box(x, 6.0, DESK), _box(x + 0.55, 5.1, CHAIR)]
    rects += [(7.6, 8.8, 11.6, 10.0)]               # meeting table with chairs round it
    rects += [_box(x, 10.35, CHAIR) for x in (8.0, 9.35, 10.7)]
    rects += [_box(x, 7.95, CHAIR) for x in (8.0, 10.7)]
    rects += [(2.5, 13.9, 7.5, 14.8)]               # bench along the top wall
    rects += [_box(x, 13.0, CHAIR) for x in (3.2, 5.6)]
    rects += [(18.9, 4.5, 19.8, 8.5)]               # cabinets on the right wall
    rects += [(14.0, 10.5, 15.6, 11.3), _box(14.55, 11.65, CHAIR)]  # a desk on its own
    rects += [_box(3.0, 9.5, CHAIR), _box(16.8, 2.9, CHAIR)]          # stray chairs
    return rects


def hospital_rects() -> list[Rect]:
    """A corridor along x with three rooms on each side, each opening through one doorway."""
    rects = perimeter()
    lo, hi = 6.0, 8.8                               # corridor walls' outer faces (corridor 2.4 m)
    doors_low = (2.6, 9.3, 16.4)                    # doorway left edges, rooms below the corridor
    doors_high = (4.4, 11.2, 17.6)                  # rooms above the corridor
    for y0, doors in ((lo, doors_low), (hi - WALL, doors_high)):
        x = 0.0
        for d in doors:
            rects.append((x, y0, d, y0 + WALL))
            x = d + 1.0
        rects.append((x, y0, WIDTH_M, y0 + WALL))
    for xw in (6.6, 13.4):                          # partitions between rooms
        rects += [(xw, 0.0, xw + WALL, lo), (xw, hi, xw + WALL, HEIGHT_M)]
    # rooms below: two beds | one bed and one table | one table
    rects += [_box(0.8, 0.6, BED), _box(3.6, 0.6, BED)]
    rects += [_box(8.0, 0.6, BED), _box(11.2, 3.2, TABLE)]
    rects += [_box(16.0, 2.2, TABLE)]
    # rooms above: one table | two beds | one bed and one table
    rects += [_box(2.2, 11.4, TABLE)]
    rects += [_box(8.2, 12.4, BED), _box(11.0, 12.4, BED)]
    rects += [_box(14.6, 12.4, BED), _box(17.6, 10.2, TABLE)]
    return rects


def rasterise(rects: list[Rect], geometry: GridGeometry) -> np.ndarray:
    """Boolean obstacle grid: cells whose centre lies inside any rectangle."""
    rows, cols = np.indices(geometry.shape)
    x, y = geometry.cell_center(rows, cols)
    occupied = np.zeros(geometry.shape, dtype=bool)
    for x0, y0, x1, y1 in rects:
        occupied |= (x >= x0) & (x < x1) & (y >= y0) & (y < y1)
    return occupied


def design(name: str) -> World:
    """The drawn world ``lab`` or ``hospital`` (without start/goal pairs)."""
    rects = {'lab': lab_rects, 'hospital': hospital_rects}[name]()
    geometry = GridGeometry(width=round(WIDTH_M / RESOLUTION), height=round(HEIGHT_M / RESOLUTION),
                            resolution=RESOLUTION)
    occupied = rasterise(rects, geometry)
    return World(name=name, geometry=geometry, occupied=occupied, known=np.ones_like(occupied))


def main(argv: list[str] | None = None) -> int:
    """Write the drawn worlds as map_server YAML + PGM (default: the bundled worlds folder)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', type=Path, default=None, help='folder (default: bundled worlds)')
    args = parser.parse_args(argv)
    for name in ('lab', 'hospital'):
        path = (args.out / f'{name}.yaml') if args.out else bundled_world_path(name)
        save_world(design(name), path)
        print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
