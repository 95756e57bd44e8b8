#!/usr/bin/env bash
# Run every test of the suite on a fresh machine: sets up .venv and the colcon workspace first.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/setup_env.sh
# shellcheck source=/dev/null
source scripts/ros_env.sh
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
python -m ruff check src tests bench
python -m mypy --config-file mypy.ini   # type-checks the packages under src/ (see mypy.ini)
python -m pytest "$@"
