"""docs/bag_convergence_drive.png: bag_convergence on a robot-shaped log without a true map
(regenerate: python scripts/bag_convergence_figure.py).

The log of scripts/log_figure.py (8 sonars, a scan every 0.25 s for 240 s, odometry 0.3 s late, a
drive between rows of posts, no OccupancyGrid), every rule, measured every 400 readings (50 scans).
"""
from __future__ import annotations

import json
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests'))
sys.path.insert(0, str(ROOT / 'scripts'))

from log_figure import drive_log  # noqa: E402

from sonar_fusion_experiments.bag_convergence import main as bag_convergence  # noqa: E402


def main(out: Path = ROOT / 'docs' / 'bag_convergence_drive.png') -> Path:
    with tempfile.TemporaryDirectory() as tmp:
        log = drive_log(Path(tmp))
        assert bag_convergence(['--bag', str(log.path), '--sensor-ring', str(log.ring_yaml), '--every', '400',
                                '--out', tmp]) == 0
        doc = json.loads((Path(tmp) / 'bag_convergence.json').read_text())
        shutil.copy(Path(tmp) / 'bag_convergence.png', out)
    print(f'wrote {out} ({len(doc["rules"]["bayes"]["readings"])} measurements per rule)')
    return out


if __name__ == '__main__':
    main()
