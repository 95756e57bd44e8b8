"""Fill numba's cache with what the mapper and bag_to_map compile: every rule's kernel alone and
fused together, for narrow and for wide cones, the neighbour-safe passes, the laser's ray kernel
and the bag reader's record walk.

    python3 -m fusion_mapper.warm [--rules bayes,dempster_shafer]

Run it once after a build (a robot's ``colcon build``; ``scripts/setup_env.sh`` does), so that no
node's first start compiles (README, "Speed"). The cache is the user's
(``$XDG_CACHE_HOME/sonar_fusion/numba``, or NUMBA_CACHE_DIR when set).
"""
from __future__ import annotations

import argparse
import os
import time

from .grids import warm_up
from .laser import warm_up_rays
from .mcap_bulk import warm_up as warm_bag_reader
from .rules import RULES


def warm(rules: tuple[str, ...] = RULES, *, together: bool = True) -> float:
    """Compile (or load) the kernels of ``rules`` (and of them fused together) and the bag
    reader's record walk; returns the seconds taken."""
    t0 = time.perf_counter()
    warm_up(*rules, together=together, any_cone=True)
    warm_bag_reader()
    warm_up_rays(rules[0] if rules else 'bayes')     # one compiled ray kernel serves every rule
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    """The command line: warm the cache, say how long it took and where it is."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rules', default=','.join(RULES), help='comma-separated rules (default: all four)')
    args = parser.parse_args(argv)
    rules = tuple(r for r in args.rules.split(',') if r)
    bad = [r for r in rules if r not in RULES]
    if bad:
        parser.error(f'unknown rule {", ".join(bad)}: one of {", ".join(RULES)}')
    seconds = warm(rules, together=len(rules) > 1)
    print(f'numba cache warm for {", ".join(rules)} in {seconds:.1f} s ({os.environ.get("NUMBA_CACHE_DIR")})')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
