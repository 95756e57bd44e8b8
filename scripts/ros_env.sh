# Source me: the ROS 2 environment of this checkout (venv + workspace overlay).
#   source scripts/ros_env.sh                  venv, AMENT_PREFIX_PATH, ros2_ws/install overlay
#   source scripts/ros_env.sh --no-workspace   venv and AMENT_PREFIX_PATH only
_sf_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export VIRTUAL_ENV="$_sf_root/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"
# The editable installs put the console scripts where setup.cfg says (lib/<pkg>, as ros2 run wants)
# (the harness last, so first on PATH: its table1 is the one the forwarder in astar_planner calls)
for _sf_pkg in sonar_fusion_common sonar_sim fusion_mapper astar_planner sonar_fusion_experiments; do
  case ":$PATH:" in *":$VIRTUAL_ENV/lib/$_sf_pkg:"*) ;; *) PATH="$VIRTUAL_ENV/lib/$_sf_pkg:$PATH" ;; esac
done
unset _sf_pkg
# The PyPI wheels do not set AMENT_PREFIX_PATH; the ament index of the venv lives at its prefix.
case ":${AMENT_PREFIX_PATH:-}:" in
  *":$VIRTUAL_ENV:"*) ;;
  *) export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
esac
export COLCON_HOME="$_sf_root/ros2_ws/.colcon"
if [ "${1:-}" != "--no-workspace" ] && [ -f "$_sf_root/ros2_ws/install/setup.bash" ]; then
  # colcon's setup scripts read unset variables: allow that while sourcing them
  case $- in *u*) _sf_nounset=1; set +u ;; *) _sf_nounset= ;; esac
  # shellcheck source=/dev/null
  source "$_sf_root/ros2_ws/install/setup.bash"
  [ -n "$_sf_nounset" ] && set -u
  unset _sf_nounset
fi
unset _sf_root
