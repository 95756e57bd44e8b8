"""The README's figure of a map from a slow, long, robot-shaped log (regenerate: python scripts/log_figure.py).

A synthetic log like a real robot's: 8 sonars at the robot's centre (20 degree beams, 0.17-5 m),
a scan every 0.25 s for 240 s, odometry at 20 Hz arriving 0.3 s late, a drive from (0, 0) through
(16.9, -9) to (30, 6) m between rows of posts. bag_to_map (Bayes, auto extent) maps it; the figure
shows the map as it grew, the drive, and the start extent it outgrew.
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests'))

from robot_logs import line, posts_along, write_log  # noqa: E402

from fusion_mapper.bag_to_map import replay  # noqa: E402


def drive(t: float) -> tuple[float, float, float]:
    """(0, 0) -> (16.9, -9) in 130 s, then -> (30, 6) in 110 s."""
    return line((0.0, 0.0), (16.9, -9.0), 130.0)(t) if t <= 130.0 else line((16.9, -9.0), (30.0, 6.0), 110.0)(t - 130)


def drive_log(folder: Path):
    """The log (robot_logs.Log) in ``folder``: a scan every 0.25 s for 240 s, odometry at 20 Hz
    0.3 s late, the drive between its rows of posts."""
    posts = np.concatenate([posts_along(line((0.0, 0.0), (16.9, -9.0), 130.0), 130.0, n=40, offset=1.6),
                            posts_along(line((16.9, -9.0), (30.0, 6.0), 110.0), 110.0, n=36, offset=1.6)])
    return write_log(Path(folder) / 'drive', np.arange(0, 240, 0.25), np.arange(0, 240.01, 0.05), drive,
                     posts=posts, pose_delay=0.3)


def main(out: Path = ROOT / 'docs' / 'robot_log_map.png') -> Path:
    with tempfile.TemporaryDirectory() as tmp:
        log = drive_log(Path(tmp))
        live = replay(log.path, ring=str(log.ring_yaml), rule='bayes')
    c = live.counters.summary()
    g = live.geometry
    occ = live.occupancy().astype(float)
    img = np.where(occ < 0, 0.5, 1.0 - occ / 100.0)
    fig, ax = plt.subplots(figsize=(8, 6.2), dpi=110)
    x1, y1 = g.origin_x + g.width * g.resolution, g.origin_y + g.height * g.resolution
    ax.imshow(img, cmap='gray', vmin=0, vmax=1, origin='lower', interpolation='nearest',
              extent=(g.origin_x, x1, g.origin_y, y1))
    t = np.linspace(0, 240, 400)
    xy = np.array([drive(v)[:2] for v in t])
    ax.plot(xy[:, 0], xy[:, 1], color='tab:orange', lw=1.2, label='drive (odometry)')
    ax.add_patch(plt.Rectangle((0, 0), 20, 15, fill=False, ls='--', color='tab:blue', label='start extent 20 x 15 m'))
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.set_title(f'bag_to_map, Bayes: {c["fused"]} of {c["received"]} readings fused, map grew {c["grown"]} times\n'
                 f'to {g.width} x {g.height} cells at {g.resolution} m (scans at 4 Hz, poses 0.3 s late)', fontsize=9)
    ax.legend(loc='upper left', fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    print(f'wrote {out}: {c["fused"]}/{c["received"]} fused, map {g.width} x {g.height}, origin '
          f'({g.origin_x:g}, {g.origin_y:g})')
    return out


if __name__ == '__main__':
    main()
