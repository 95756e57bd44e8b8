#!/usr/bin/env bash
# Build every ament_cmake interface package under ros2_ws/interfaces/<pkg>/ (.msg/.srv/.action and
# rosidl_generate_interfaces) into the workspace's install tree, ros2_ws/install/<pkg>, with colcon:
# ros2_ws/install/setup.bash then puts each on AMENT_PREFIX_PATH, PYTHONPATH and LD_LIBRARY_PATH.
# Called by scripts/setup_env.sh once .venv exists; run it by hand after editing an interface.
#
# PyPI has no wheel of these packages (tf2_msgs, and the suite's own messages), but it has the
# CMake tool chain that builds them (ament_cmake, rosidl_default_generators: pinned in
# requirements.txt). The message wheels' exported CMake files name include folders of the machine
# that built them; scripts/cmake_overlay.py writes patched copies into a prefix put first on
# CMAKE_PREFIX_PATH (ros2_ws/build/wheel_cmake_overlay).
#
# ros2_ws/interfaces/COLCON_IGNORE keeps these packages out of the `colcon build` of src/ (a real
# ROS 2 install has them from its distribution); here they are named with --paths.
#
# Fast when nothing changed: a stamp in the install tree holds a hash of the interface sources and
# one of the tool chain (requirements.txt, this script, the overlay script, the checkout's path).
# A changed tool chain rebuilds from scratch, changed sources incrementally. A failed build prints
# colcon's log and exits 1.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
[ -x .venv/bin/python ] || { echo "[interfaces] .venv is missing: run scripts/setup_env.sh" >&2; exit 1; }

shopt -s nullglob
packages=()
for xml in ros2_ws/interfaces/*/package.xml; do packages+=("$(basename "$(dirname "$xml")")"); done
shopt -u nullglob
[ ${#packages[@]} -gt 0 ] || exit 0

stamp=ros2_ws/install/.interfaces.stamp
toolchain="$(printf '%s\n' "$root" | cat - requirements.txt scripts/build_interfaces.sh scripts/cmake_overlay.py \
  | sha256sum | cut -d' ' -f1)"
# every file of the interface packages, by name and content
sources="$(cd ros2_ws/interfaces && find . -type f -print0 | LC_ALL=C sort -z | xargs -0 sha256sum | sha256sum \
  | cut -d' ' -f1)"
want="toolchain $toolchain
sources $sources
packages ${packages[*]}"
have="$(cat "$stamp" 2>/dev/null || true)"

installed=1
for pkg in "${packages[@]}"; do
  [ -f "ros2_ws/install/$pkg/share/$pkg/package.xml" ] || installed=0
done
if [ "$have" = "$want" ] && [ $installed = 1 ]; then
  exit 0
fi

# what an earlier build installed that is gone, or everything of it when the tool chain changed
old_packages="$(sed -n 's/^packages //p' <<<"$have")"
if [ "$(sed -n 's/^toolchain //p' <<<"$have")" != "$toolchain" ]; then
  stale="$old_packages ${packages[*]}"
else
  stale="$(comm -23 <(tr ' ' '\n' <<<"$old_packages" | sort -u) <(printf '%s\n' "${packages[@]}" | sort -u) | tr '\n' ' ')"
fi
for pkg in $stale; do
  case "$pkg" in ''|*/*|.*) continue ;; esac
  rm -rf "ros2_ws/build/$pkg" "ros2_ws/install/$pkg"
done
# without the sources' hash until the build has succeeded (a failed build is retried incrementally)
mkdir -p ros2_ws/install
printf 'toolchain %s\npackages %s\n' "$toolchain" "${packages[*]}" > "$stamp"

for tool in cmake cc c++; do
  command -v "$tool" >/dev/null 2>&1 || {
    echo "[interfaces] building ${packages[*]} needs $tool (Debian: apt-get install cmake g++ ninja-build)" >&2; exit 1; }
done
generator=(); if command -v ninja >/dev/null 2>&1; then generator=(-G Ninja); fi

echo "[interfaces] building ${packages[*]} from their definitions (the first build takes a minute or two)"
start=$SECONDS
# shellcheck source=/dev/null
source scripts/ros_env.sh --no-workspace
overlay="$root/ros2_ws/build/wheel_cmake_overlay"
mkdir -p ros2_ws/build
python scripts/cmake_overlay.py "$overlay" >/dev/null
jobs="$(nproc 2>/dev/null || echo 2)"
log="$root/ros2_ws/build/interfaces.log"
paths=(); for pkg in "${packages[@]}"; do paths+=("interfaces/$pkg"); done
if ! (cd ros2_ws && CMAKE_BUILD_PARALLEL_LEVEL="$jobs" colcon --log-base log build --paths "${paths[@]}" \
      --event-handlers console_direct+ parallel_status- \
      --cmake-args "${generator[@]}" -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF \
        "-DCMAKE_PREFIX_PATH=$overlay;$VIRTUAL_ENV" "-DPython3_EXECUTABLE=$VIRTUAL_ENV/bin/python" \
      >"$log" 2>&1); then
  cat "$log" >&2
  echo "[interfaces] the build of ${packages[*]} failed (log above, also in ros2_ws/build/interfaces.log)" >&2
  exit 1
fi
for pkg in "${packages[@]}"; do
  [ -f "ros2_ws/install/$pkg/share/$pkg/package.xml" ] || {
    cat "$log" >&2; echo "[interfaces] $pkg was not installed (log above)" >&2; exit 1; }
done
printf '%s\n' "$want" > "$stamp"
echo "[interfaces] built ${packages[*]} in $((SECONDS - start)) s"
