"""``bag_convergence``: how fast each rule's map of a bag fills in, where there is no true map.

A robot's log has no true map, so no fitness (eq. 19) and no pairs to plan: what can be measured
is how much of the map is known. The bag is replayed as ``bag_to_map`` replays it (the same
flags), once per rule, and after every ``--every`` readings (default 2000: 250 sensing points of an
8-sonar ring, the step of ``table1 --convergence``) this records:

- ``known``: the fraction of the map's cells touched by a reading (the map may grow: of its cells
  then), and ``known_m2``, their area;
- ``decided``: the fraction of the known cells the rule's map calls free or occupied, as
  map_saver writes them (below ``free_thresh`` 0.25, above ``occupied_thresh`` 0.65), the rest
  being unknown in the PGM.

Writes DIR/bag_convergence.json and DIR/bag_convergence.png (one curve per rule).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from fusion_mapper.bag_replay import BagError
from fusion_mapper.bag_to_map import add_spec_flags, replay
from fusion_mapper.config import OFFLINE, flag
from fusion_mapper.rules import RULES
from sonar_fusion_common.mapio import MapFile

EVERY = 2000                  # readings between two measurements: 250 sensing points of an 8-sonar ring
MEASURES = ('known', 'known_m2', 'decided')
FREE, OCCUPIED = MapFile.free_thresh, MapFile.occupied_thresh


def _measure(grid) -> dict[str, float]:
    """The map's known fraction, known area and the decided fraction of its known cells."""
    seen = grid.seen()
    known = int(np.count_nonzero(seen))
    prob = grid.map()[seen]
    decided = int(np.count_nonzero((prob < FREE) | (prob > OCCUPIED)))
    res = grid.geometry.resolution
    return {'known': known / seen.size, 'known_m2': known * res * res, 'decided': decided / known if known else 0.0,
            'cells': float(seen.size)}


def curves(bag: str | Path, rule: str, *, every: int = EVERY, **options) -> dict[str, list[float]]:
    """One rule's curves over a bag: after every ``every`` readings (and at the end), the readings
    received and fused so far and :data:`MEASURES` (and the map's cells)."""
    out: dict[str, list[float]] = {k: [] for k in ('readings', 'fused', *MEASURES, 'cells')}

    def record(intake, t: int) -> None:
        c = intake.live.counters.summary()
        if out['readings'] and out['readings'][-1] == c['received']:     # the end, right after a full
            for values in out.values():                                   # batch: the end replaces it
                values.pop()
        out['readings'].append(float(c['received']))
        out['fused'].append(float(c['fused']))
        for k, v in _measure(intake.live.grid).items():
            out[k].append(v)
    replay(bag, batch=every, on_batch=record, fusion_rule=rule, **options)
    return out


def convergence(bag: str | Path, rules: tuple[str, ...], *, every: int = EVERY, **options) -> dict:
    """The JSON document: the bag, the step and, per rule, its curves."""
    return {'bag': str(bag), 'every': every, 'rules': {rule: curves(bag, rule, every=every, **options)
                                                       for rule in rules}}


def figure(doc: dict, path: Path, title: str = '') -> Path:
    """bag_convergence.png: cells known (fraction, area) and decided against readings, per rule."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    labels = {'known': 'cells known (fraction of the map)', 'known_m2': 'area known (m²)',
              'decided': 'known cells decided free or occupied'}
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for ax, m in zip(axes, MEASURES, strict=True):
        for rule, values in doc['rules'].items():
            ax.plot(values['readings'], values[m], label=rule, marker='.' if len(values[m]) < 30 else None)
        ax.set_title(labels[m])
        ax.set_xlabel('readings')
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(title or f'{Path(doc["bag"]).name}: every {doc["every"]} readings')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='bag_convergence', description=__doc__.splitlines()[0].strip('`'))
    parser.add_argument('--bag', required=True, help='rosbag2 directory, .mcap/.db3 file or ROS 1 .bag')
    parser.add_argument('--out', type=Path, required=True, help='output folder')
    parser.add_argument('--rules', default=','.join(RULES), help='comma-separated rules (default all four)')
    parser.add_argument('--every', type=int, default=EVERY, metavar='READINGS',
                        help=f'readings between two measurements (default {EVERY}; a laser scan counts its beams)')
    parser.add_argument('--no-figure', action='store_true')
    add_spec_flags(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = _parser()
    args = parser.parse_args(argv)
    rules = tuple(r for r in args.rules.split(',') if r)
    bad = [r for r in rules if r not in RULES]
    if bad or not rules:
        parser.error(f'unknown rule(s) {", ".join(bad)}; choose from {", ".join(RULES)}')
    if args.every < 1:
        parser.error('--every must be >= 1')
    if args.fusion_rule is not None:
        parser.error(f'{flag("fusion_rule")}: give --rules (every rule is fused, one after the other)')
    options = {name: getattr(args, name) for name in OFFLINE if getattr(args, name) is not None}
    t0 = time.perf_counter()
    try:
        doc = convergence(args.bag, rules, every=args.every, **options)
    except (BagError, ValueError, OSError) as exc:
        parser.exit(2, f'bag_convergence: {" ".join(str(exc).split())}\n')
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / 'bag_convergence.json').write_text(json.dumps(doc, indent=1))
    for rule, v in doc['rules'].items():
        print(f'{rule:16s} known {v["known"][0]:.3f} after {v["readings"][0]:.0f} readings, {v["known"][-1]:.3f} '
              f'({v["known_m2"][-1]:.1f} m²) after {v["readings"][-1]:.0f}; decided {v["decided"][-1]:.3f}')
    if not args.no_figure:
        figure(doc, args.out / 'bag_convergence.png')
    print(f'wrote {args.out}/bag_convergence.json{"" if args.no_figure else ", bag_convergence.png"} '
          f'({time.perf_counter() - t0:.1f} s)', file=sys.stdout)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
