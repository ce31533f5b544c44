#!/usr/bin/env bash
# weedbot workspace wrapper: sets the workspace up when needed (tools/bootstrap.sh),
# then runs a command inside its environment. Nothing has to be sourced by hand.
#
#   ./ws main [args]            the main job: replay the bundled bag through the graph
#   ./ws test [pytest args]     all tests
#   ./ws run PKG EXECUTABLE ... one node or tool, as `ros2 run` would
#   ./ws graph FILE.yaml        start a node graph (the project's launch replacement)
#   ./ws bag record|play|info   rosbag2/MCAP bags, as `ros2 bag` would
#   ./ws COMMAND [args]         any other command inside the environment
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
"$root/tools/bootstrap.sh"

venv="$root/.venv"
export VIRTUAL_ENV="$venv"
export PATH="$venv/bin:$PATH"
export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$venv${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
# colcon's setup script expects unset variables to be tolerated.
set +u
# shellcheck disable=SC1091
COLCON_CURRENT_PREFIX="$root/install" . "$root/install/setup.sh"
set -u

# ROS traffic stays on this machine unless a user widens it on purpose (README, "On the robot").
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-37}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# Large shared-memory segments for images, UDP only on loopback (see the file's comment).
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE-$root/src/weed_bringup/config/fastdds.xml}"  # set it empty for Fast DDS defaults
export PYTHONUNBUFFERED=1
export WEEDBOT_ROOT="$root"

run_executable() {  # ros2 run: <prefix>/lib/<package>/<executable> on AMENT_PREFIX_PATH
  local package="$1" executable="$2" prefix
  shift 2
  IFS=':' read -r -a prefixes <<< "$AMENT_PREFIX_PATH"
  for prefix in "${prefixes[@]}"; do
    if [ -x "$prefix/lib/$package/$executable" ]; then
      exec "$prefix/lib/$package/$executable" "$@"
    fi
  done
  echo "ws: no executable '$executable' in package '$package' (searched lib/$package under AMENT_PREFIX_PATH)" >&2
  exit 2
}

case "${1:-}" in
  "")     sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
  main)   shift; run_executable weed_bringup main "$@" ;;
  test)   shift; cd "$root"; exec python -m pytest "$@" ;;
  run)    shift; [ $# -ge 2 ] || { echo "usage: ./ws run PACKAGE EXECUTABLE [args]" >&2; exit 2; }
          run_executable "$@" ;;
  graph)  shift; run_executable weed_graph graph "$@" ;;
  bag)    shift; run_executable weed_bag bag "$@" ;;
  *)      exec "$@" ;;
esac
