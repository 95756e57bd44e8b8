"""``table1``: the paper's Table 1 reproduced, with seeded intervals and paper-style figures.

For each world and rule: simulate the ring at ``--points`` random points, fuse the same readings
with every rule (same sensor model), plan the world's 30 start/goal pairs with A* on each map and
report Sum Len(P), Sum alpha_d(P) (eq. 20, gamma 1.2), fitness (eq. 19), paths found, cells
of the paths on true obstacles, unsafe paths (true clearance below the robot radius) and the
smallest true clearance, next to the paper's numbers. Writes DIR/table1.md,
DIR/table1.json and PNG figures.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from scipy import stats
from tqdm import tqdm

from fusion_mapper.grids import DEFAULT_DOMBI_LAMBDA
from fusion_mapper.laser import scan_readings
from fusion_mapper.pipeline import fuse_readings
from fusion_mapper.readings import Readings
from fusion_mapper.rules import RULES
from fusion_mapper.sensor_model import AXIS_FOV_SCALE, SonarModel
from sonar_sim.geometry import compose
from sonar_sim.laser import Laser, laser_rng, measure_laser
from sonar_sim.simulate import Noise, simulate
from sonar_sim.world import BUNDLED_WORLDS, World, load_world

from .astar import PlannerConfig
from .metrics import MapEvaluation, TrueMapDistances, evaluate_map

#: Table 1 of the paper: (Sum Len(P) m, Sum alpha_d(P), fitness); Dombi on the hospital was not planned.
PAPER = {
    'lab': {'fuzzy_max': (472.0, 4253.0, 0.8223), 'fuzzy_dombi': (523.0, 3954.0, 0.7349),
            'dempster_shafer': (465.0, 4385.0, 0.8529), 'bayes': (458.0, 3591.0, 0.8753)},
    'hospital': {'fuzzy_max': (592.0, 3568.0, 0.7257), 'fuzzy_dombi': (None, None, 0.2374),
                 'dempster_shafer': (552.0, 3492.0, 0.6239), 'bayes': (500.5, 3224.0, 0.8125)},
}
SENSORS = ('sonar', 'laser', 'both')
LASER_STRIDE = 5          # table1 fuses every 5th beam of the 751 (1.8 degree beams): 151 per scan
FIELDS = ('fitness', 'fitness_free', 'fitness_perimeter', 'sum_length_m', 'sum_alpha', 'found', 'collisions',
          'unsafe_paths', 'min_clearance_m', 'sum_length_common_m', 'sum_alpha_common', 'common')
COUNTS = ('found', 'collisions', 'unsafe_paths', 'common')


@dataclass
class Cell:
    """One (world, rule, seed) run."""

    evaluation: MapEvaluation
    map: np.ndarray


def run(worlds: list[World], rules: tuple[str, ...], seeds: list[int], *, points: int, noise: Noise,
        echo_model: str, model: SonarModel | None, dombi_lambda: float, config: PlannerConfig,
        progress: bool | None = None, readings_for=None, sensors: str = 'sonar', laser: Laser | None = None,
        laser_stride: int = LASER_STRIDE, laser_model: SonarModel | None = None) -> dict[str, dict[str, list[Cell]]]:
    """Every (world, rule, seed): simulate (or take ``readings_for(world, seed)``), fuse, evaluate.

    ``sensors``: ``sonar`` (the paper's ring), ``laser`` (a scanner at the same sensing points,
    every ``laser_stride``-th beam) or ``both`` fused into one grid. The sonar readings of a seed
    are the same whatever ``sensors`` says (the laser draws its noise from a stream of its own)."""
    if sensors not in SENSORS:
        raise ValueError(f'sensors must be one of {", ".join(SENSORS)}, got "{sensors}"')
    out: dict[str, dict[str, list[Cell]]] = {w.name: {r: [] for r in rules} for w in worlds}
    model = model if model is not None else SonarModel.for_echo_model(echo_model)
    laser = laser if laser is not None else Laser()
    enabled = sys.stderr.isatty() if progress is None else progress
    with tqdm(total=len(worlds) * len(seeds) * len(rules), desc='table1', disable=not enabled, file=sys.stderr,
              leave=True) as bar:
        for world in worlds:
            truth = TrueMapDistances(world)
            for seed in seeds:
                scans = None if readings_for else simulate(world, num_points=points, seed=seed, noise=noise,
                                                           echo_model=echo_model)
                readings = readings_for(world, seed) if readings_for else Readings.from_scans(scans)
                beams = None
                if sensors != 'sonar':
                    if scans is None:
                        raise ValueError('--sensors laser|both simulates the laser: not with --bag')
                    beams = simulated_laser_readings(world, scans.poses, laser, seed, laser_stride)
                fused = fuse_readings(None if sensors == 'laser' else readings, world, rules, model, dombi_lambda,
                                      laser=beams, laser_model=laser_model)
                for rule, res in fused.items():
                    ev = evaluate_map(res.map, world, config=config, truth=truth)
                    out[world.name][rule].append(Cell(ev, res.map))
                    bar.set_postfix_str(f'{world.name} {rule} seed {seed}', refresh=False)
                    bar.update()
                _common_sums(out[world.name], rules)
    return out


def simulated_laser_readings(world: World, poses: np.ndarray, laser: Laser, seed: int, stride: int) -> Readings:
    """The scanner fired at the sonar's sensing ``poses``: its beams (every ``stride``-th) as readings."""
    ranges = measure_laser(world, laser, poses, laser_rng(seed))
    sensor = compose(poses, laser.mount)[:, 0]
    return scan_readings(sensor, laser.angle_min, laser.angle_increment, ranges, laser.range_min, laser.range_max,
                         stride=stride)


def _common_sums(cells: dict[str, list[Cell]], rules: tuple[str, ...]) -> None:
    """Sums over the pairs that every rule with any path found (in this seed): rules then compare
    on the same paths. Rules that found no path at all are left out of the intersection."""
    latest = [cells[r][-1].evaluation for r in rules]
    planners = [ev for ev in latest if ev.found] or latest
    common = [i for i in range(latest[0].pairs) if all(ev.plans[i] is not None for ev in planners)]
    for ev in latest:
        ev.common = len(common)
        ev.common = len(common) if ev.found else 0
        ev.sum_length_common_m = sum(ev.path_metrics[i].length_m for i in common) if ev.found else 0.0
        ev.sum_alpha_common = sum(ev.path_metrics[i].alpha for i in common) if ev.found else 0.0


def _interval(values: list[float]) -> tuple[float, list[float]]:
    mean = float(np.mean(values))
    if len(values) < 2:
        return mean, [mean, mean]
    half = float(stats.t.ppf(0.975, len(values) - 1) * np.std(values, ddof=1) / math.sqrt(len(values)))
    return mean, [mean - half, mean + half]


def summarise(results: dict[str, dict[str, list[Cell]]], seeds: list[int]) -> dict:
    """The JSON document: ``{"worlds": {world: {rule: {field: value, ...}}}}``.

    With several seeds each field holds the mean over seeds, ``<field>_ci95`` the 95% t-interval of
    the mean and ``per_seed`` the raw values.
    """
    doc: dict = {'seeds': seeds, 'worlds': {}}
    for world, rules in results.items():
        doc['worlds'][world] = {}
        for rule, cells in rules.items():
            rows = [c.evaluation.as_dict() | {'sum_length_common_m': c.evaluation.sum_length_common_m,
                                               'sum_alpha_common': c.evaluation.sum_alpha_common,
                                               'common': c.evaluation.common} for c in cells]
            entry: dict = {}
            for f in FIELDS:
                if f == 'min_clearance_m':      # the smallest over seeds (None: no path in any seed)
                    found = [r[f] for r in rows if r[f] is not None]
                    entry[f] = min(found) if found else None
                    continue
                values = [float(r[f]) for r in rows]
                if len(seeds) > 1:
                    entry[f], entry[f + '_ci95'] = _interval(values)
                else:
                    entry[f] = values[0] if f not in COUNTS else int(values[0])
            entry['pairs'] = rows[0]['pairs']
            if len(seeds) > 1:
                entry['per_seed'] = {f: [r[f] for r in rows] for f in FIELDS}
            paper = PAPER.get(world, {}).get(rule)
            if paper:
                entry['paper'] = {'sum_length_m': paper[0], 'sum_alpha': paper[1], 'fitness': paper[2]}
            doc['worlds'][world][rule] = entry
    return doc


def _fmt(entry: dict, field: str, digits: int) -> str:
    value = entry[field]
    text = f'{value:.{digits}f}'
    if field + '_ci95' in entry:
        lo, hi = entry[field + '_ci95']
        text += f' [{lo:.{digits}f}, {hi:.{digits}f}]'
    return text


def _clearance(entry: dict) -> str:
    value = entry.get('min_clearance_m')
    return '-' if value is None else f'{value:.2f}'


def markdown(doc: dict) -> str:
    """Table 1 as Markdown, ours beside the paper's."""
    n = len(doc['seeds'])
    head = (f'Seeds: {", ".join(map(str, doc["seeds"]))}' + (' (mean [95% interval])' if n > 1 else '') + '\n\n'
            '| world | rule | Sum Len(P) m | paper | Sum alpha_d(P) | paper | fitness (eq. 19) | paper | f_B | f_P '
            '| found | collisions | unsafe paths | min clearance m | common pairs: Sum Len / Sum alpha |\n'
            '|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n')
    lines = []
    for world, rules in doc['worlds'].items():
        for rule, e in rules.items():
            paper = e.get('paper', {})

            def pv(key: str, digits: int, paper=paper) -> str:
                return '-' if paper.get(key) is None else f'{paper[key]:.{digits}f}'
            found = _fmt(e, 'found', 1) if n > 1 else str(e['found'])
            lines.append(f'| {world} | {rule} | {_fmt(e, "sum_length_m", 1)} | {pv("sum_length_m", 1)} | '
                         f'{_fmt(e, "sum_alpha", 0)} | {pv("sum_alpha", 0)} | {_fmt(e, "fitness", 4)} | '
                         f'{pv("fitness", 4)} | {_fmt(e, "fitness_free", 3)} | {_fmt(e, "fitness_perimeter", 3)} | '
                         f'{found}/{e["pairs"]} | {_fmt(e, "collisions", 1 if n > 1 else 0)} | '
                         f'{_fmt(e, "unsafe_paths", 1 if n > 1 else 0)} | {_clearance(e)} | '
                         f'{_fmt(e, "sum_length_common_m", 1)} / {_fmt(e, "sum_alpha_common", 0)} '
                         f'({_fmt(e, "common", 1 if n > 1 else 0)}) |')
    return head + '\n'.join(lines) + '\n'


def figures(out: Path, world: World, cells: dict[str, Cell]) -> list[Path]:
    """Paper-style figures: the true map and each rule's map with the 30 paths drawn on it."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    g = world.geometry
    extent = (g.origin_x, g.origin_x + g.size_m[0], g.origin_y, g.origin_y + g.size_m[1])
    panels = [('true map', world.true_map(), None)] + [(r, c.map, c.evaluation) for r, c in cells.items()]
    written = []
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6))
    for ax, (title, prob, ev) in zip(np.atleast_1d(axes), panels, strict=True):
        ax.imshow(prob, cmap='gray_r', vmin=0, vmax=1, origin='lower', extent=extent, interpolation='nearest')
        if ev is not None:
            for plan, m in zip(ev.plans, ev.path_metrics, strict=True):
                if plan is not None:      # safe paths blue, unsafe ones (too close to a true obstacle) red
                    ax.plot(plan.points[:, 0], plan.points[:, 1], lw=1.2 if m.unsafe else 0.8,
                            color='tab:red' if m.unsafe else 'tab:blue')
            title = f'{title}: f={ev.fitness.total:.3f}, {ev.found}/{ev.pairs} paths, {ev.unsafe_paths} unsafe'
        else:
            for (sx, sy), (gx, gy) in world.pairs:
                ax.plot([sx, gx], [sy, gy], 'o', ms=2, color='tab:blue')
        ax.set_title(title, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f'{world.name}: true map and fused maps with the A* paths', fontsize=10)
    fig.tight_layout()
    path = out / f'fig_{world.name}.png'
    fig.savefig(path, dpi=110)
    # and one file per panel, as the paper's figures 1-10: <world>_true.png, <world>_<rule>.png
    renderer = fig.canvas.get_renderer()
    for ax, (title, _, ev) in zip(np.atleast_1d(axes), panels, strict=True):
        name = 'true' if ev is None else title
        bbox = ax.get_tightbbox(renderer).transformed(fig.dpi_scale_trans.inverted())
        panel = out / f'{world.name}_{name}.png'
        fig.savefig(panel, dpi=110, bbox_inches=bbox)
        written.append(panel)
    plt.close(fig)
    written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point (``ros2 run astar_planner table1`` or ``table1`` in the venv)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0].strip('`'))
    parser.add_argument('--out', type=Path, default=Path('out/table1'), help='output folder')
    parser.add_argument('--seeds', type=int, default=1, help='number of seeds (mean and 95%% interval)')
    parser.add_argument('--seed', type=int, default=1, help='first seed')
    parser.add_argument('--points', type=int, default=4500, help='sensing points per run')
    parser.add_argument('--world', default=','.join(BUNDLED_WORLDS), help='comma-separated worlds or map YAMLs')
    parser.add_argument('--rules', default=','.join(RULES), help='comma-separated rules')
    parser.add_argument('--range-noise', type=float, default=Noise().range_std, help='range noise std (m)')
    parser.add_argument('--bearing-noise', type=float, default=math.degrees(Noise().bearing_std),
                        help='direction noise std (deg)')
    parser.add_argument('--echo-model', choices=('axis', 'cone'), default='axis')
    parser.add_argument('--dombi-lambda', type=float, default=DEFAULT_DOMBI_LAMBDA)
    base = SonarModel()
    parser.add_argument('--k-e', type=float, default=base.k_e, help='sensor model k_E (same for every rule)')
    parser.add_argument('--k-o', type=float, default=base.k_o, help='sensor model k_O')
    parser.add_argument('--delta-r', type=float, default=base.delta_r, help='sensor model delta_r (m)')
    parser.add_argument('--fov-scale', type=float, default=None,
                        help="the model's cone as a fraction of the field of view (default: the echo model's, "
                             f"{AXIS_FOV_SCALE} for axis, 1 for cone)")
    parser.add_argument('--lethal', type=float, default=PlannerConfig().lethal_threshold,
                        help='map value from which a cell is blocked (default 0.65, as map_saver)')
    parser.add_argument('--cost-weight', type=float, default=PlannerConfig().cost_weight,
                        help='w in step cost = length x (1 + w p)')
    parser.add_argument('--bag', default=None,
                        help='comma-separated bags, one per --world, to map from instead of simulating')
    parser.add_argument('--sensors', choices=SENSORS, default='sonar',
                        help='sonar (the paper\'s ring), laser (a Hokuyo-like scanner at the same points) or both')
    parser.add_argument('--laser-stride', type=int, default=LASER_STRIDE,
                        help='fuse every n-th of the 751 laser beams (the beam widens to n steps)')
    parser.add_argument('--no-figures', action='store_true')
    args = parser.parse_args(argv)
    if args.seeds < 1 or args.points < 1 or args.laser_stride < 1:
        parser.error('--seeds, --points and --laser-stride must be >= 1')
    if args.bag and args.sensors != 'sonar':
        parser.error('--sensors laser|both simulates the laser, --bag reads sonar readings: choose one')
    rules = tuple(r for r in args.rules.split(',') if r)
    bad = [r for r in rules if r not in RULES]
    if bad:
        parser.error(f'unknown rule(s) {", ".join(bad)}; choose from {", ".join(RULES)}')
    try:
        worlds = [load_world(w) for w in args.world.split(',') if w]
        noise = Noise(range_std=args.range_noise, bearing_std=math.radians(args.bearing_noise))
    except (ValueError, OSError) as exc:
        parser.error(str(exc))
    missing = [w.name for w in worlds if len(w.pairs) == 0]
    if missing:
        parser.error(f'world(s) {", ".join(missing)} have no start/goal pairs (<world>_pairs.yaml; make_pairs)')
    seeds = list(range(args.seed, args.seed + args.seeds))
    try:
        model = replace(SonarModel.for_echo_model(args.echo_model), k_e=args.k_e, k_o=args.k_o,
                        delta_r=args.delta_r)
        if args.fov_scale is not None:
            model = replace(model, fov_scale=args.fov_scale)
        config = PlannerConfig(lethal_threshold=args.lethal, cost_weight=args.cost_weight)
    except ValueError as exc:
        parser.error(str(exc))
    readings_for = None
    if args.bag:
        from fusion_mapper.bag_replay import BagError
        from fusion_mapper.bag_to_map import bag_readings
        bags = args.bag.split(',')
        if len(bags) != len(worlds) or len(seeds) != 1:
            parser.error('--bag needs one bag per --world and a single seed')
        try:
            by_world = {w.name: bag_readings(b, model=model) for w, b in zip(worlds, bags, strict=True)}
        except BagError as exc:
            parser.exit(2, f'table1: {exc}\n')

        def readings_for(world, seed, by_world=by_world):
            return by_world[world.name]
    t0 = time.perf_counter()
    results = run(worlds, rules, seeds, points=args.points, noise=noise, echo_model=args.echo_model, model=model,
                  dombi_lambda=args.dombi_lambda, config=config, readings_for=readings_for, sensors=args.sensors,
                  laser_stride=args.laser_stride)
    doc = summarise(results, seeds)
    doc['settings'] = {'bag': args.bag, 'points': args.points, 'echo_model': args.echo_model,
                       'sensors': args.sensors, 'laser_stride': args.laser_stride,
                       'range_noise_m': args.range_noise,
                       'bearing_noise_deg': args.bearing_noise, 'dombi_lambda': args.dombi_lambda,
                       'sensor_model': asdict(model), 'planner': asdict(config)}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / 'table1.json').write_text(json.dumps(doc, indent=1))
    table = markdown(doc)
    (args.out / 'table1.md').write_text(table)
    if not args.no_figures:
        for world in worlds:
            figures(args.out, world, {r: results[world.name][r][0] for r in rules})
    print(table, flush=True)
    print(f'wrote {args.out}/table1.md, table1.json{"" if args.no_figures else ", fig_*.png"} '
          f'({time.perf_counter() - t0:.1f} s)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
