# SmartBSP development and CI image (x86_64, CPU): training, ONNX export, the PyBullet twin, tests.
#
#   docker build -f docker/dev.Dockerfile -t smartbsp:dev .
#   docker run --rm smartbsp:dev                         # the test suite
#   docker run --rm -v "$PWD/runs:/src/runs" smartbsp:dev \
#       smartbsp twin run twin/worlds/scenario1_seed0.json --out runs/first
FROM python:3.11-slim-bookworm

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    MPLBACKEND=Agg

WORKDIR /src
# the CPU build of torch first, so that the project's torch==2.13.0 does not pull a CUDA build
RUN pip install "torch==2.13.0" --index-url https://download.pytorch.org/whl/cpu
COPY . .
RUN pip install -e ".[dev]"

CMD ["python", "-m", "pytest"]
