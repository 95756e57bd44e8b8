"""Benchmark (issue 22): long sparse laser logs through the installed ``bag_to_map``, one table.

Logs (written once, then reused from ``--cache``): the building-like and campus-like logs of
``laser_logs.py`` and the simulator's dense laser bag (``record_bag --laser --points N``). Each is
mapped as a user would, ``bag_to_map --scan-topics /scan --range-topics "" --fusion-rule RULE``,
idle and (``--loaded``) beside two busy processes (``python3 -c 'while True: pass'``). Per run:
beams/s (the log's laser beams over the command's wall time, start-up included), the command's
peak RSS (its own rusage), the map's size, and against the log's own end points: walls kept,
precision and the driven path free, the same for the plain log-odds reference
(:func:`laser_metrics.reference_map`).

    source scripts/ros_env.sh
    python bench/bench_laser_logs.py                      # quick: Bayes, idle
    python bench/bench_laser_logs.py --loaded --ds        # the full table
    python bench/bench_laser_logs.py --scale 0.1 --logs building,campus   # small logs
    python bench/bench_laser_logs.py --logs building,building-nan,building-grazing   # variants
"""
from __future__ import annotations

import argparse
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import laser_metrics as metrics  # noqa: E402
from laser_logs import LaserLog, describe, ensure_log, log_from_bag, truth_path  # noqa: E402

from sonar_fusion_common.mapio import load_map  # noqa: E402
from sonar_sim.laser import Laser  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
LOGS = ('building', 'campus', 'sim')
#: variants of the building and campus logs, as suffixes: -nan (the no-returns written as NaN),
#: -grazing (beams meeting a wall more than GRAZING_DEG from its normal return nothing), or both
VARIANTS = ('nan', 'grazing')
GRAZING_DEG = 80.0
RULES = {'bayes': 'Bayes', 'dempster_shafer': 'DS'}


@dataclass
class Run:
    """One bag_to_map run."""

    log: str
    rule: str
    busy: int
    wall: float
    rss_mb: float
    load: float
    fused: int
    received: int
    dropped: str
    score: metrics.Score


def sim_log(cache: Path, points: int) -> tuple[Path, LaserLog]:
    """The simulator's laser bag (``record_bag --laser``) and its scans, written unless cached."""
    bag = cache / f'sim_laser_{points}'
    truth = truth_path(bag)
    if not (bag.is_dir() and truth.exists()):
        if bag.exists():
            shutil.rmtree(bag)
        record = shutil.which('record_bag') or sys.exit('record_bag not found: source scripts/ros_env.sh')
        subprocess.run([record, '--laser', '--points', str(points), '--out', str(bag)], check=True,
                       capture_output=True)
        laser = Laser()
        log_from_bag(bag, (laser.x, laser.y, laser.yaw), shape='sim').save(truth)
    return bag, LaserLog.load(truth)


#: Runs a command and writes its wall time (s) and peak RSS (kB, its own rusage) to argv[1]. A small
#: launcher: a child forked straight from this (large) process would report this process's RSS as
#: its peak (exec keeps the high-water mark of the memory it replaces).
LAUNCHER = ('import os, subprocess, sys, time; t0 = time.perf_counter(); p = subprocess.Popen(sys.argv[2:]); '
            '_, status, usage = os.wait4(p.pid, 0); wall = time.perf_counter() - t0; '
            'open(sys.argv[1], "w").write(f"{wall} {usage.ru_maxrss}"); '
            'sys.exit(os.waitstatus_to_exitcode(status))')


def bag_to_map(bag: Path, out: Path, rule: str) -> tuple[float, float, str]:
    """(wall s, peak RSS MB, stdout) of the installed command on ``bag``."""
    exe = shutil.which('bag_to_map') or sys.exit('bag_to_map not found: source scripts/ros_env.sh')
    cmd = [exe, '--bag', str(bag), '--out', str(out), '--scan-topics', '/scan', '--range-topics', '',
           '--fusion-rule', rule]
    with tempfile.TemporaryDirectory() as tmp:
        stats = Path(tmp) / 'stats'
        res = subprocess.run([sys.executable, '-c', LAUNCHER, str(stats), *cmd], capture_output=True, text=True)
        if res.returncode:
            sys.exit(f'bag_to_map failed ({res.returncode}) on {bag}:\n{res.stderr}')
        wall, kb = stats.read_text().split()
    return float(wall), float(kb) / 1024, res.stdout


def busy_processes(n: int) -> list[subprocess.Popen]:
    """``n`` processes spinning a core each (killed by the caller)."""
    return [subprocess.Popen(['python3', '-c', 'while True: pass']) for _ in range(n)]


def pct(v: float) -> str:
    """A fraction as a whole percentage."""
    return '-' if v is None or math.isnan(v) else f'{100 * v:.0f} %'


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cache', type=Path, default=Path(tempfile.gettempdir()) / 'sonar_fusion_laser_logs',
                        help='folder of the logs (reused) and maps (default: in the temp folder)')
    parser.add_argument('--logs', default=','.join(LOGS),
                        help=f'which logs, of {",".join(LOGS)}; building and campus also with the suffixes '
                        f'-nan (no-returns as NaN), -grazing (no return beyond {GRAZING_DEG:g} degrees of incidence), '
                        '-grazing-nan')
    parser.add_argument('--scale', type=float, default=1.0, help='fraction of the building and campus logs')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--sim-points', type=int, default=1000, help='sensing points of the simulator bag '
                        '(751 beams each)')
    parser.add_argument('--ds', action='store_true', help='also dempster_shafer')
    parser.add_argument('--loaded', action='store_true', help='also each run beside two busy processes')
    parser.add_argument('--repeats', type=int, default=1, help='runs of each; the fastest is shown')
    args = parser.parse_args()
    logs = [n for n in args.logs.split(',') if n]
    unknown = [n for n in logs if n not in LOGS and not (n.split('-')[0] in ('building', 'campus') and
                                                         set(n.split('-')[1:]) <= set(VARIANTS))]
    if unknown:
        parser.error(f'unknown log {unknown[0]} (logs: {", ".join(LOGS)}, with -nan, -grazing)')
    args.cache.mkdir(parents=True, exist_ok=True)
    head = subprocess.run(['git', '-C', str(ROOT), 'rev-parse', '--short', 'HEAD'], capture_output=True,
                          text=True).stdout.strip() or '?'
    print(f'# bag_to_map on laser logs: commit {head}, {os.cpu_count()} cores, '
          f'{time.strftime("%Y-%m-%d %H:%M")}, load average at start {os.getloadavg()[0]:.2f}')
    bags: dict[str, tuple[Path, LaserLog]] = {}
    for name in logs:
        t0 = time.perf_counter()
        if name == 'sim':
            bags[name] = sim_log(args.cache, args.sim_points)
        else:
            shape, *variants = name.split('-')
            suffix = f'_s{args.scale:g}' if args.scale != 1.0 else ''
            bags[name] = ensure_log(shape, args.cache / f'{name}{suffix}_seed{args.seed}', seed=args.seed,
                                    scale=args.scale, no_return_as='nan' if 'nan' in variants else 'inf',
                                    grazing_deg=GRAZING_DEG if 'grazing' in variants else 0.0)
        print(f'- {describe(bags[name][1])} ({bags[name][0].name}, ready in {time.perf_counter() - t0:.1f} s)')
    refs: dict[str, metrics.Score] = {}
    ref_sizes: dict[str, str] = {}
    for name, (_, log) in bags.items():
        t0 = time.perf_counter()
        data, g = metrics.reference_map(log.sensor_poses, log.angles, log.ranges, range_max=log.range_max)
        refs[name] = metrics.score(data, g, log.sensor_poses, log.angles, log.ranges, log.odom_poses[:, :2])
        ref_sizes[name] = f'{g.width} x {g.height}'
        print(f'  reference map of {name}: {g.width} x {g.height} cells in {time.perf_counter() - t0:.1f} s: '
              f'walls kept {pct(refs[name].walls_kept)}, precision {pct(refs[name].precision)}, path free '
              f'{pct(refs[name].path_free)}')
    rules = ['bayes'] + (['dempster_shafer'] if args.ds else [])
    runs: list[Run] = []
    for busy in [0] + ([2] if args.loaded else []):
        procs = busy_processes(busy)
        try:
            for name, (bag, log) in bags.items():
                for rule in rules:
                    out = args.cache / 'maps' / f'{bag.name}_{rule}_{busy}busy'
                    best = None
                    for _ in range(args.repeats):
                        load = os.getloadavg()[0]
                        wall, rss, text = bag_to_map(bag, out, rule)
                        if best is None or wall < best[0]:
                            best = (wall, rss, text, load)
                    assert best is not None
                    wall, rss, text, load = best
                    m = re.search(r'(\d+) readings fused of (\d+)', text)
                    fused, received = (int(m.group(1)), int(m.group(2))) if m else (-1, -1)
                    d = re.search(r'dropped: (.*)', text)
                    c = re.search(r'(\d+) readings clipped', text)
                    dropped = (d.group(1) if d else '?') + (f', clipped {c.group(1)}' if c and int(c.group(1)) else '')
                    mp = load_map(out.with_suffix('.yaml'))
                    s = metrics.score(mp.data, mp.geometry, log.sensor_poses, log.angles, log.ranges,
                                      log.odom_poses[:, :2])
                    runs.append(Run(name, rule, busy, wall, rss, load, fused, received, dropped, s))
                    print(f'  {name} {rule} {busy} busy: {wall:.1f} s, {rss:.0f} MB, load {load:.2f}, '
                          f'fused {fused} of {received}, dropped {runs[-1].dropped}', flush=True)
        finally:
            for p in procs:
                p.kill()
                p.wait()
    print(f'load average at the end {os.getloadavg()[0]:.2f}\n')
    print('| log | rule | beams | beams/s idle | beams/s, 2 busy | peak RSS | map | walls kept (ref) | '
          'precision (ref) | path free (ref) | dropped |')
    print('|---|---|---|---|---|---|---|---|---|---|---|')
    for name, (_, log) in bags.items():
        for rule in rules:
            idle = next(r for r in runs if (r.log, r.rule, r.busy) == (name, rule, 0))
            loaded = next((r for r in runs if (r.log, r.rule, r.busy) == (name, rule, 2)), None)
            s, ref = idle.score, refs[name]
            w, h = s.size_m
            lo = '-' if loaded is None else \
                f'{log.beams / loaded.wall:,.0f} ({loaded.wall:.1f} s, x{loaded.wall / idle.wall:.1f})'
            print(f'| {name} | {RULES[rule]} | {log.beams:,} | {log.beams / idle.wall:,.0f} ({idle.wall:.1f} s) | '
                  f'{lo} | {idle.rss_mb:.0f} MB | {s.width} x {s.height} ({w:.0f} x {h:.0f} m) | '
                  f'{pct(s.walls_kept)} ({pct(ref.walls_kept)}) | {pct(s.precision)} ({pct(ref.precision)}) | '
                  f'{pct(s.path_free)} ({pct(ref.path_free)}) | {idle.dropped} |')
    print(f'\nreference: log-odds +{metrics.HIT} / {metrics.MISS}, cut at {metrics.CUT:g} m; its maps '
          + ', '.join(f'{n} {ref_sizes[n]}' for n in bags) + '. Wall cells: hit by end points of '
          f'>= {metrics.WALL_SCANS} scans; precision: occupied cells within {metrics.NEAR_END} m of an end point; '
          f'path: cells within {metrics.NEAR_PATH} m of the odometry. Load: 1-minute load average before each run '
          '(' + ', '.join(f'{r.log} {r.rule} {r.busy} busy {r.load:.1f}' for r in runs) + ').')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
