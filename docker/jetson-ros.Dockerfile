# SmartBSP's ROS 1 node (`smartbsp ros`) for the Jetson Nano: JetPack 4.6 (L4T r32.7.1), ROS Noetic.
# README.md, "On the car with ROS", has the launch order (roscore, jetracer_ros, rplidar_ros, this).
#
#   docker build -f docker/jetson-ros.Dockerfile -t smartbsp:jetson-ros .
#   docker run --rm -it --runtime nvidia --network host smartbsp:jetson-ros _fov_deg:=120 _range_m:=0.8
#
# The base image builds ROS Noetic from source on Ubuntu 18.04 into /opt/ros/noetic for the system
# Python 3.6; the vehicle runtime needs Python 3.8 (dataclasses, numpy 1.19, onnxruntime 1.10). So:
# a Python 3.8 venv with the Jetson image's pins (docker/requirements-jetson.txt) and the pure-Python
# packages rospy needs, seeing ROS's own Python packages (rospy, genpy, the messages) through
# setup.bash, and tf2 (tf2_py has a compiled binding, tf2_ros sits on it) built again for Python 3.8
# into /opt/ros_py38, sourced on top. ORT_WHEEL as in docker/jetson.Dockerfile.
ARG ROS_BASE=dustynv/ros:noetic-ros-base-l4t-r32.7.1
FROM ${ROS_BASE}

ARG ORT_WHEEL=onnxruntime==1.10.0
ARG ROS_ROOT=/opt/ros/noetic
# numpy 1.19.5's aarch64 wheel dies with "Illegal instruction" on Jetson unless the core is named
ENV OPENBLAS_CORETYPE=ARMV8 \
    DEBIAN_FRONTEND=noninteractive \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    ROS_ROOT=${ROS_ROOT} \
    PATH=/opt/venv/bin:$PATH
SHELL ["/bin/bash", "-o", "pipefail", "-c"]

# Ubuntu 18.04 (bionic) is frozen, so its package versions no longer move: no apt pins needed.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3.8 python3.8-venv python3.8-dev build-essential \
    && rm -rf /var/lib/apt/lists/* \
    && python3.8 -m venv /opt/venv \
    && /opt/venv/bin/pip install --upgrade "pip<24.1" "setuptools>=61,<70" wheel

WORKDIR /opt/smartbsp
COPY docker/requirements-jetson.txt /tmp/requirements-jetson.txt
# rospy's own imports (rospkg, catkin_pkg, yaml, netifaces) and catkin's message generators (empy)
RUN pip install -r /tmp/requirements-jetson.txt "${ORT_WHEEL}" \
        "rospkg==1.5.0" "catkin_pkg==0.5.2" "empy==3.3.4" "netifaces==0.11.0" "defusedxml==0.7.1"

# tf2 for Python 3.8: tf2_msgs, tf2, tf2_py and tf2_ros from the Noetic release, nothing the base has
WORKDIR /opt/ros_py38_ws
RUN source "${ROS_ROOT}/setup.bash" \
    && pip install "rosinstall_generator==0.1.23" "vcstool==0.3.0" \
    && rosinstall_generator tf2_ros tf2_py --rosdistro noetic --deps --exclude RPP --tar > tf2.rosinstall \
    && mkdir src && vcs import --input tf2.rosinstall src \
    && catkin_make_isolated --install --install-space /opt/ros_py38 \
        -DPYTHON_EXECUTABLE=/opt/venv/bin/python -DCMAKE_BUILD_TYPE=Release \
    && rm -rf /opt/ros_py38_ws/build_isolated /opt/ros_py38_ws/devel_isolated

WORKDIR /opt/smartbsp
COPY pyproject.toml README.md ./
COPY smartbsp smartbsp
COPY deploy deploy
COPY training training
COPY twin twin
# -I: check the installed package, not the sources in the working directory
RUN pip install --no-deps . \
    && source /opt/ros_py38/setup.bash \
    && python -I -c "import rospy, tf2_ros, deploy.ros_node, sys; assert 'torch' not in sys.modules"

# ROS's environment for every process in the container, then the node (arguments: _param:=value)
RUN printf '#!/bin/bash\nsource "%s/setup.bash"\nsource /opt/ros_py38/setup.bash\nexec "$@"\n' "${ROS_ROOT}" \
        > /usr/local/bin/smartbsp-ros-env \
    && chmod +x /usr/local/bin/smartbsp-ros-env
ENTRYPOINT ["/usr/local/bin/smartbsp-ros-env", "smartbsp", "ros"]
CMD []
