"""Write docs/parameters.md from the nodes' parameter specs (the one source of their parameters).

    source scripts/ros_env.sh && python scripts/parameters_doc.py
"""
from __future__ import annotations

import importlib
from pathlib import Path

from sonar_fusion_common.params import markdown_table

ROOT = Path(__file__).resolve().parents[1]
NODES = (('sonar_sim', 'sonar_sim_node', 'sonar_sim.nodes.sim_node'),
         ('fusion_mapper', 'fusion_mapper_node', 'fusion_mapper.nodes.mapper_node'),
         ('fusion_mapper', 'evidence_merger', 'fusion_mapper.nodes.merger_node'),
         ('astar_planner', 'astar_planner_node', 'astar_planner.nodes.planner_node'))


def document() -> str:
    """docs/parameters.md's text."""
    parts = ['# Node parameters\n\n',
             'Generated from each node\'s spec (`PARAMETERS`) by `python scripts/parameters_doc.py`; a test checks it '
             'is current. `ros2 param describe` shows the same descriptions and ranges. bag_to_map takes '
             'fusion_mapper_node\'s offline parameters as flags of the same names (`k_e` -> `--k-e`; '
             '`bag_to_map --help`).\n']
    for package, node, module in NODES:
        spec = importlib.import_module(module).PARAMETERS
        parts.append(f'\n## `ros2 run {package} {node}`\n\n{markdown_table(spec)}')
    return ''.join(parts)


def main() -> int:
    """Write the file."""
    (ROOT / 'docs' / 'parameters.md').write_text(document())
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
