"""bag_to_map throughput, memory and the cost of a growing map.

    python bench/bench_bag_to_map.py [--big 20] [--ten 10]

1. The bundled bag (bags/lab, 36,000 readings): readings/s in process (warm, best of 3) and as
   the command (process start-up included).
2. A bag ``--ten`` times the bundled one (record_bag --points 45000, 360,000 readings): the
   command's wall time, best of 3, with the simulator's model (--fov-scale 0.3 --clear-on-max
   off, as the demo maps its bags) and with the real-sonar defaults (full cone, clearing on),
   and the same bag read message by message (the reader before the chunk-at-a-time one).
3. A bag ``--big`` times larger (record_bag, same world): readings/s and peak RSS of the command,
   against the bundled bag's peak RSS (memory must stay flat).
4. A slow robot-shaped drive from (0, 0) to (-30, 25) m: the auto extent (the map grows in
   chunks) against the same map pre-sized to the final extent (fixed), best of 3 each.
"""
from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests'))

from robot_logs import line, posts_along, write_log  # noqa: E402

from fusion_mapper.bag_to_map import replay  # noqa: E402


def best(f, n: int = 3) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return min(times)


_PEAK = ('import atexit, resource, sys; atexit.register(lambda: print("peak_rss_kb", '
         'resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)); ')
_MEASURED = _PEAK + 'from fusion_mapper.bag_to_map import cli; cli(sys.argv[1:])'     # the installed command
_ONE_BY_ONE = _PEAK + ('import fusion_mapper.bag_to_map as b; from functools import partial; '
                       'b.replay = partial(b.replay, bulk=False); b.cli(sys.argv[1:])')


def command(bag: Path, out: Path, *extra: str, code: str = _MEASURED) -> tuple[float, float, str]:
    """(wall s, peak RSS MB, stdout) of one bag_to_map process."""
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, '-c', code, '--bag', str(bag), '--out', str(out), *extra],
                         capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if res.returncode:
        raise SystemExit(f'bag_to_map failed on {bag}: {res.stderr}')
    peak = int(res.stdout.split('peak_rss_kb')[-1]) / 1024 if 'peak_rss_kb' in res.stdout else math.nan
    return dt, peak, res.stdout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--big', type=int, default=20, help='size of the large bag in bundled bags')
    parser.add_argument('--ten', type=int, default=10, help='size of the timed bag in bundled bags')
    args = parser.parse_args()
    bundled = ROOT / 'bags' / 'lab'
    n = 4500 * 8
    replay(bundled)                                      # warm the compiled kernels
    t = best(lambda: replay(bundled))
    print(f'bundled bag, in process: {t:.2f} s for {n} readings = {n / t:,.0f} readings/s')
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        dt, rss_small, _ = command(bundled, tmp / 'small')
        print(f'bundled bag, command:    {dt:.2f} s = {n / dt:,.0f} readings/s including start-up; '
              f'peak RSS {rss_small:.0f} MB')
        ten = tmp / 'ten'
        subprocess.run([sys.executable, '-m', 'sonar_sim.bag_record', '--world', 'lab', '--points',
                        str(4500 * args.ten), '--seed', '1', '--out', str(ten)], check=True, capture_output=True)
        nt = 4500 * 8 * args.ten
        for label, flags, code in (('simulator model', ('--fov-scale', '0.3', '--clear-on-max', 'off'), _MEASURED),
                                   ('real-sonar defaults', (), _MEASURED),
                                   ('simulator model, message by message', ('--fov-scale', '0.3', '--clear-on-max',
                                                                            'off'), _ONE_BY_ONE)):
            dt = min(command(ten, tmp / 'tenmap', *flags, code=code)[0] for _ in range(3))
            print(f'{args.ten}x bag ({nt:,} readings), {label}: {dt:.2f} s = {nt / dt:,.0f} readings/s '
                  f'(wall, process start-up included)')
        big = tmp / 'big'
        subprocess.run([sys.executable, '-m', 'sonar_sim.bag_record', '--world', 'lab', '--points',
                        str(4500 * args.big), '--seed', '1', '--out', str(big)], check=True, capture_output=True)
        dt, rss_big, _ = command(big, tmp / 'bigmap')
        nb = 4500 * 8 * args.big
        print(f'{args.big}x bag ({nb:,} readings), command: {dt:.2f} s = {nb / dt:,.0f} readings/s; '
              f'peak RSS {rss_big:.0f} MB (bundled bag {rss_small:.0f} MB)')
        traj = line((0.0, 0.0), (-30.0, 25.0), 600.0)
        log = write_log(tmp / 'drive', np.arange(0, 600, 0.05), np.arange(0, 600.01, 0.02), traj,
                        posts=posts_along(traj, 600.0, n=200))
        ring = str(log.ring_yaml)
        grown = replay(log.path, ring=ring)
        g = grown.geometry
        t_auto = best(lambda: replay(log.path, ring=ring))
        t_fixed = best(lambda: replay(log.path, ring=ring, geometry=g, map_extent='fixed'))
        print(f'drive to (-30, 25) ({log.readings:,} readings, map {g.width} x {g.height}, grew '
              f'{grown.counters.grown} times): auto {t_auto:.2f} s, pre-sized {t_fixed:.2f} s, '
              f'growth costs {100 * (t_auto / t_fixed - 1):+.1f} %')


if __name__ == '__main__':
    main()
