# twowheel_ros on ROS 2 Jazzy: dependencies from rosdep, the package built with colcon.
# Build from the repository root:   docker build -f docker/Dockerfile -t twowheel_ros:jazzy .
# (or `docker compose -f docker/compose.yaml build`). See README.md, section Docker.
FROM ros:jazzy-ros-base

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV WS=/ws \
    PYTHONUNBUFFERED=1 \
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST

# Only package.xml first, so the dependency layer is rebuilt only when it changes.
COPY package.xml ${WS}/src/twowheel_ros/package.xml
COPY requirements/runtime.txt /tmp/runtime.txt

# rosdep resolves every key of package.xml to Debian packages. The three PyPI-only
# Python libraries (no Debian package in every rosdep database) are skipped there and
# installed with pip at the versions pinned in requirements/runtime.txt.
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3-pip python3-dev build-essential \
    && rosdep update --rosdistro "${ROS_DISTRO}" \
    && rosdep install --from-paths "${WS}/src" --ignore-src -y --rosdistro "${ROS_DISTRO}" \
         --skip-keys "python3-mcap-pip python3-smbus2 python3-spidev" \
    && grep -E '^(mcap|smbus2|spidev)==' /tmp/runtime.txt > /tmp/pip-only.txt \
    && pip3 install --no-cache-dir --break-system-packages -r /tmp/pip-only.txt \
    && rm -rf /var/lib/apt/lists/*

# The package sources (only what colcon needs, so no .venv or build output is copied).
COPY setup.py setup.cfg ${WS}/src/twowheel_ros/
COPY resource ${WS}/src/twowheel_ros/resource
COPY twowheel_ros ${WS}/src/twowheel_ros/twowheel_ros
COPY config ${WS}/src/twowheel_ros/config
COPY launch ${WS}/src/twowheel_ros/launch

WORKDIR ${WS}
RUN source "/opt/ros/${ROS_DISTRO}/setup.bash" \
    && colcon build --packages-select twowheel_ros \
    && rm -rf build log

COPY docker/entrypoint.sh /entrypoint.sh
RUN chmod +x /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["twowheel_bringup", "--sim"]
