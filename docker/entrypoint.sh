#!/usr/bin/env bash
# Source ROS 2 Jazzy and the twowheel_ros workspace, then run the given command
# (default in the image: `twowheel_bringup --sim`). Any `ros2 ...` or node executable
# works as the command, e.g. `docker run ... twowheel_ros:jazzy twowheel_design`.
set -eo pipefail
# The setup scripts read unset variables, so -u is not enabled here.
source "/opt/ros/${ROS_DISTRO}/setup.bash"
source "${WS:-/ws}/install/setup.bash"
exec "$@"
