"""``ros2 run astar_planner table1``: kept where users know it; the harness itself lives in
``sonar_fusion_experiments`` (it simulates, and the planner does not depend on the simulator)."""
from __future__ import annotations

import importlib
import sys


def table1() -> int:
    """Run ``sonar_fusion_experiments.table1``, or say in one line that it is not installed."""
    try:
        module = importlib.import_module('sonar_fusion_experiments.table1')
    except ModuleNotFoundError as exc:
        print(f'table1: needs the sonar_fusion_experiments package, which is not installed ({exc}); '
              f'build it too: colcon build --packages-up-to sonar_fusion_experiments', file=sys.stderr)
        return 2
    return module.main()
