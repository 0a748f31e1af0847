# SmartBSP on-vehicle runtime for the Jetson Nano, JetPack 4.6 (L4T r32.7.1, Ubuntu 18.04).
# Python 3.8, numpy 1.19, onnxruntime, pyserial, python-can: no torch, no scipy.
#
#   docker build -f docker/jetson.Dockerfile -t smartbsp:jetson .
#   docker run --rm -it --runtime nvidia --device /dev/ttyACM0 --device /dev/ttyUSB0 smartbsp:jetson \
#       drive --bridge serial:///dev/ttyACM0 --lidar rplidar:///dev/ttyUSB0 --goal 3 0
#
# ORT_WHEEL: the onnxruntime to install. The default is the CPU wheel from PyPI; for CUDA and
# TensorRT pass the JetPack 4.6 onnxruntime-gpu 1.10/1.11 wheel for Python 3.8 (a path in the
# build context or a URL), and select the provider with --providers at run time.
ARG L4T_BASE=nvcr.io/nvidia/l4t-base:r32.7.1
FROM ${L4T_BASE}

ARG ORT_WHEEL=onnxruntime==1.10.0
# OPENBLAS_CORETYPE: numpy 1.19.5's aarch64 wheel bundles an OpenBLAS whose CPU detection dies
# with "Illegal instruction" on Jetson boards (numpy issue 18131); naming the core avoids the
# detection. Set before any RUN, since the build itself imports numpy.
ENV DEBIAN_FRONTEND=noninteractive \
    OPENBLAS_CORETYPE=ARMV8 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PATH=/opt/venv/bin:$PATH

# Ubuntu 18.04 (bionic) is frozen, so its package versions no longer move: no apt pins needed.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3.8 python3.8-venv python3.8-dev build-essential \
    && rm -rf /var/lib/apt/lists/* \
    && python3.8 -m venv /opt/venv \
    && /opt/venv/bin/pip install --upgrade "pip<24.1" "setuptools>=61,<70" wheel

WORKDIR /opt/smartbsp
COPY docker/requirements-jetson.txt /tmp/requirements-jetson.txt
RUN pip install -r /tmp/requirements-jetson.txt "${ORT_WHEEL}"

COPY pyproject.toml README.md ./
COPY smartbsp smartbsp
COPY deploy deploy
COPY training training
COPY twin twin
# -I: check the installed package, not the sources in the working directory
RUN pip install --no-deps . \
    && python -I -c "import deploy.planner, deploy.actors, sys; assert 'torch' not in sys.modules" \
    && python -I -c "from deploy.actors import SHIPPED_MODELS as s; assert all((f / 'manifest.json').is_file() for f in s), s"

ENTRYPOINT ["smartbsp"]
CMD ["--help"]
