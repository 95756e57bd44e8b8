#!/usr/bin/env bash
# The fleet demo: three simulated robots in the hospital world, each with its own mapper publishing
# its evidence, one evidence_merger and one planner on the merged map, as separate processes over
# DDS on this machine (sets up .venv and the workspace first). It ends by itself and prints the
# merged map's fitness against each robot's, and the bytes each robot's evidence took a second
# against its raw readings. Arguments are passed on (--points, --rate, --rule, --world).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/setup_env.sh
# shellcheck source=/dev/null
source scripts/ros_env.sh
python -m sonar_fusion_experiments.fleet_demo "$@"
