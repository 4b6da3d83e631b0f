# wam with every extra, CPU build; `docker run` runs the demo.
#
#   docker build -t wam .
#   docker run --rm -v "$PWD/wam-demo:/work/wam-demo" wam            # wam demo
#   docker run --rm wam wam --help
#
# GPU image (NVIDIA Container Toolkit; run with --gpus all): a CUDA base image, PyPI's torch (the
# CUDA build on Linux x86_64) and PyPI's warp-lang (CUDA compiled in, needs only the driver):
#   docker build -t wam-gpu --build-arg BASE=nvidia/cuda:13.0.0-runtime-ubuntu24.04 \
#       --build-arg TORCH_SPEC=torch==2.13.0 --build-arg TORCH_INDEX= .
#   docker run --rm --gpus all wam-gpu wam demo --device cuda
ARG BASE=python:3.12-slim-bookworm
FROM ${BASE}

# torch comes from PyTorch's CPU index unless TORCH_INDEX is empty (then PyPI's CUDA build).
ARG TORCH_SPEC=torch==2.13.0+cpu
ARG TORCH_INDEX=https://download.pytorch.org/whl/cpu
ENV DEBIAN_FRONTEND=noninteractive PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLBACKEND=Agg WARP_CACHE_PATH=/root/.cache/wam/warp

# A compiler for the packages without a wheel for this Python (pybullet on 3.12); open3d's runtime
# libraries; Python itself where the base image has none (the CUDA images).
RUN apt-get update \
    && apt-get install -y --no-install-recommends build-essential ca-certificates libusb-1.0-0 \
       libgomp1 libgl1 libegl1 \
    && if ! command -v python3 >/dev/null; then \
         apt-get install -y --no-install-recommends python3 python3-venv python3-dev; fi \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/wam
COPY . .
RUN if [ -n "$TORCH_INDEX" ]; then export PIP_EXTRA_INDEX_URL="$TORCH_INDEX"; fi \
    && WAM_TORCH_SPEC="$TORCH_SPEC" bash scripts/install.sh \
    && .venv/bin/wam --help >/dev/null

ENV PATH=/opt/wam/.venv/bin:$PATH
WORKDIR /work
CMD ["wam", "demo"]
