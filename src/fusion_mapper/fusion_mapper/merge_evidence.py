"""``merge_evidence``: merge the evidence files of separate bag_to_map runs into one map.

Each file is one robot's (or one bag's) evidence; the merged map equals, to rounding, the map
one bag_to_map run would make from every reading (:mod:`fusion_mapper.merge`). Writes
map_server YAML + PGM and the merged evidence .npz (which merges again). Mapper checkpoints
(``<map_name>.checkpoint.npz``) are taken too.
"""
from __future__ import annotations

import argparse
import gc
import sys
import time
from pathlib import Path
from typing import NoReturn

from .evidence_io import grid_outputs, load_evidence
from .merge import merge, to_grid


def build_parser() -> argparse.ArgumentParser:
    """The command line: the evidence files and the output prefix."""
    parser = argparse.ArgumentParser(prog='merge_evidence', description=__doc__.splitlines()[0].strip('`'))
    parser.add_argument('evidence', nargs='+', type=Path,
                        help='evidence .npz files of bag_to_map (or mapper checkpoints), one rule and resolution')
    parser.add_argument('--out', type=Path, required=True,
                        help='output path without suffix: writes OUT.yaml, OUT.pgm and OUT.npz')
    return parser


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point (``ros2 run fusion_mapper merge_evidence``)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    try:
        items = [load_evidence(p) for p in args.evidence]
        merged = merge(items)
        grid = to_grid(merged)
        yaml_path, npz = grid_outputs(grid, args.out)
    except (ValueError, OSError) as exc:         # MergeError and EvidenceFileError are ValueErrors
        parser.exit(2, f'merge_evidence: {" ".join(str(exc).split())}\n')
    g = grid.geometry
    lam = f' (lambda {merged.dombi_lambda:g})' if merged.rule == 'fuzzy_dombi' else ''
    print(f'merged {len(items)} evidence files of {merged.rule}{lam}: {int(merged.count.sum())} cell updates, '
          f'{int(grid.seen().sum())} cells seen, in {time.perf_counter() - t0:.2f} s')
    print(f'map {g.width} x {g.height} cells at {g.resolution} m, origin ({g.origin_x:.6g}, {g.origin_y:.6g})')
    print(f'wrote {yaml_path}, {npz}')
    return 0


def cli(argv: list[str] | None = None) -> NoReturn:
    """The command: :func:`main`, then exit without the final garbage collections."""
    status = main(argv)
    sys.stdout.flush()
    gc.freeze()
    raise SystemExit(status)


if __name__ == '__main__':
    cli()
