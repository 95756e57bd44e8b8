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
# The interface packages built from source (scripts/build_interfaces.sh: tf2_msgs, ...) link to
# the wheels' libraries in .venv/lib. The wheels' start-up re-exec puts those on LD_LIBRARY_PATH
# only inside Python processes, in no fixed order; put them here, after the workspace's own lib
# folders, so that the built libraries load in any process (also one started with the re-exec's
# guard already set). colcon's setup scripts leave an empty entry (the current directory, to the
# loader) when LD_LIBRARY_PATH was unset: drop empty entries.
_sf_ld=""
IFS=: read -r -a _sf_dirs <<< "${LD_LIBRARY_PATH:-}"
for _sf_dir in "$VIRTUAL_ENV/lib" "$VIRTUAL_ENV"/lib/python3.*/site-packages/ros_*.libs; do
  if [ -d "$_sf_dir" ]; then _sf_dirs+=("$_sf_dir"); fi
done
for _sf_dir in "${_sf_dirs[@]}"; do
  [ -z "$_sf_dir" ] && continue
  case ":$_sf_ld:" in *":$_sf_dir:"*) ;; *) _sf_ld="${_sf_ld:+$_sf_ld:}$_sf_dir" ;; esac
done
export LD_LIBRARY_PATH="$_sf_ld"
unset _sf_ld _sf_dir _sf_dirs _sf_root
