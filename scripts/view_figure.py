"""The README's picture of what the views show, made from the bundled bag (regenerate:
python scripts/view_figure.py [--out docs/views.png]).

bags/lab (4500 points x 8 sonars on the lab world) goes through bag_to_map's mapper with the
simulator's model (cone 0.3 of the field of view, no clearing: as the demo maps its bags), Bayes.
The picture shows what the RViz config and the Foxglove layout show: the fused map, the true
map's walls, the newest scan's model cones (as ~/cones publishes them: green echo, grey no
echo), the A* plan of the world's first start/goal pair on the fused map, and the robot.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402

from astar_planner.astar import GridPlanner  # noqa: E402
from fusion_mapper.bag_to_map import replay  # noqa: E402
from fusion_mapper.cone_view import cone_outlines, newest_scan  # noqa: E402
from sonar_fusion_common.extent import window  # noqa: E402
from sonar_fusion_common.readings import Kind  # noqa: E402
from sonar_fusion_common.world import load_world  # noqa: E402
from sonar_fusion_experiments.echo_models import model_for_echo  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', type=Path, default=ROOT / 'docs' / 'views.png')
    args = parser.parse_args(argv)
    world = load_world('lab')
    model = model_for_echo('axis')
    live = replay(ROOT / 'bags' / 'lab', model=model, keep_evidence=True)
    g = world.geometry
    prob = window(live.grid.map(), live.geometry, g)            # the lab's part of the grown map
    seen = window(live.grid.seen(), live.geometry, g)
    scan = newest_scan(live.kept_sonar()[-1])
    outlines, kinds = cone_outlines(scan, model)
    start, goal = world.pairs[0]
    plan = GridPlanner(np.where(seen, prob, 0.5), g.resolution, (g.origin_x, g.origin_y)).plan(
        tuple(start), tuple(goal))
    robot = outlines[:, 0].mean(axis=0)                         # the ring's centre
    extent = (g.origin_x, g.origin_x + g.width * g.resolution, g.origin_y, g.origin_y + g.height * g.resolution)
    fig, ax = plt.subplots(figsize=(8, 6.2), dpi=100)
    shown = np.where(seen, 1.0 - prob, 0.8)                     # white free, black occupied, grey unseen
    ax.imshow(shown, origin='lower', extent=extent, cmap='gray', vmin=0, vmax=1, interpolation='nearest')
    ax.contour(np.arange(g.width) * g.resolution + g.origin_x + g.resolution / 2,
               np.arange(g.height) * g.resolution + g.origin_y + g.resolution / 2,
               world.occupied.astype(float), levels=[0.5], colors='tab:red', linewidths=0.6)
    for outline, kind in zip(outlines, kinds.tolist(), strict=True):
        ax.plot(outline[:, 0], outline[:, 1], color='tab:green' if kind == Kind.ECHO else '0.55', lw=1.2)
    ax.plot(plan.points[:, 0], plan.points[:, 1], color='tab:blue', lw=1.8, label=f'plan ({plan.length_m:.1f} m)')
    ax.plot(*start, 'o', color='tab:blue', ms=5)
    ax.plot(*goal, 's', color='tab:blue', ms=5)
    ax.add_patch(plt.Circle(tuple(robot), 0.25, color='tab:orange', zorder=5, label='robot'))
    ax.plot([], [], color='tab:red', lw=0.8, label='true walls')
    ax.plot([], [], color='tab:green', lw=1.2, label='newest cones (echo)')
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_xlabel('x (m, odom)')
    ax.set_ylabel('y (m)')
    ax.set_title(f'bags/lab fused with Bayes: {live.counters.summary()["fused"]:,} readings')
    ax.legend(loc='upper right', fontsize=8, framealpha=0.9)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out)
    plt.close(fig)
    print(f'wrote {args.out}')
    return args.out


if __name__ == '__main__':
    main()
