# One image for every Ray node (head, workers) and the driver: Ray and Python pinned to the
# package's own (ray 2.61.0, Python 3.11), the package installed with the dev constraints.
#
#   CPU (default):  docker build -t emcluster_dist:0.1.0-ray2.61.0-py311-cpu .
#   CUDA:           docker build --build-arg VARIANT=gpu --build-arg TORCH_INDEX=https://pypi.org/simple \
#                     -t emcluster_dist:0.1.0-ray2.61.0-py311-gpu .
#
# VARIANT picks the rayproject/ray base (-cpu, or -gpu with CUDA); TORCH_INDEX where torch==2.13.0
# comes from (the CPU wheel index by default, so the CPU image does not pull CUDA libraries).
# No Ray token goes into the image: it is mounted at run time (RAY_AUTH_TOKEN_PATH, SECURITY.md).
ARG RAY_VERSION=2.61.0
ARG PYTHON_TAG=py311
ARG VARIANT=cpu
FROM rayproject/ray:${RAY_VERSION}-${PYTHON_TAG}-${VARIANT}

ARG TORCH_INDEX=https://download.pytorch.org/whl/cpu
WORKDIR /home/ray/emcluster_dist
COPY --chown=ray:users pyproject.toml constraints-dev.txt README.md ./
COPY --chown=ray:users emcluster_dist ./emcluster_dist
COPY --chown=ray:users configs ./configs
RUN pip install --no-cache-dir -c constraints-dev.txt --extra-index-url "${TORCH_INDEX}" . \
    && python -c "import emcluster_dist, ray, torch; assert ray.__version__ == '2.61.0', ray.__version__"

# Token authentication on for every process started from this image (Ray 2.61's default, made explicit).
ENV RAY_AUTH_MODE=token \
    RAY_USAGE_STATS_ENABLED=0
