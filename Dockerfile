# One image for every Ray node (head, workers) and the driver: Ray and Python pinned to the
# package's own (ray 2.61.0, Python 3.11), every package at the version of requirements/base.lock.
#
#   CPU (default):  docker build -t emcluster_dist:0.1.0-ray2.61.0-py311-cpu .
#   CUDA:           docker build --build-arg VARIANT=gpu -t emcluster_dist:0.1.0-ray2.61.0-py311-gpu .
#
# VARIANT picks the rayproject/ray base (-cpu, or -gpu with CUDA). The lock holds the CPU build of
# torch (torch==2.13.0+cpu, from TORCH_INDEX, the PyTorch CPU index); the CUDA image installs
# torch==2.13.0 from PyPI instead, whose CUDA libraries torch pins exactly itself. Every other version is the lock's, and
# the build fails if what is installed differs from it (requirements/verify.py).
# No Ray token goes into the image: it is mounted at run time (RAY_AUTH_TOKEN_PATH, SECURITY.md).
ARG RAY_VERSION=2.61.0
ARG PYTHON_TAG=py311
ARG VARIANT=cpu
FROM rayproject/ray:${RAY_VERSION}-${PYTHON_TAG}-${VARIANT}

ARG VARIANT
ARG TORCH_INDEX=https://download.pytorch.org/whl/cpu
WORKDIR /home/ray/emcluster_dist
COPY --chown=ray:users requirements/base.lock requirements/verify.py ./requirements/
# The lock carries every file's sha256 and pip installs it with --require-hashes: a package whose
# bytes differ from the locked ones fails the build. CUDA: PyPI's torch==2.13.0 (with the CPU index
# too, pip would prefer 2.13.0+cpu; its hashes are not the CPU build's, so it is installed on its
# own), then the rest of the lock, hash-checked.
RUN if [ "${VARIANT}" = "gpu" ]; then \
        torch="$(python requirements/verify.py --version-of torch requirements/base.lock)" \
        && python requirements/verify.py --without torch requirements/base.lock > requirements/rest.lock \
        && pip install --no-cache-dir "torch==${torch%+cpu}" \
        && pip install --no-cache-dir --require-hashes -r requirements/rest.lock \
        && python requirements/verify.py requirements/rest.lock \
        && python -c "import torch, sys; sys.exit(torch.__version__.split('+')[0] != '${torch%+cpu}')"; \
    else \
        pip install --no-cache-dir --require-hashes --extra-index-url "${TORCH_INDEX}" -r requirements/base.lock \
        && python requirements/verify.py requirements/base.lock; \
    fi
COPY --chown=ray:users pyproject.toml README.md ./
COPY --chown=ray:users emcluster_dist ./emcluster_dist
RUN pip install --no-cache-dir --no-deps . \
    && python -c "import emcluster_dist, ray, torch; assert ray.__version__ == '2.61.0', ray.__version__" \
    && emcluster tasks corner_grid > /dev/null

# The base image gives the ray user passwordless sudo; a Ray node needs none, and a process that can
# become root turns any code a job runs into root on the node.
USER root
RUN rm -f /etc/sudoers.d/* && if [ -f /etc/sudoers ]; then sed -i '/^ray /d;/^%sudo/d' /etc/sudoers; fi \
    && ! su ray -s /bin/sh -c 'sudo -n true' 2>/dev/null \
    && mkdir -p /runs && chown ray:users /runs && chmod 2775 /runs
USER ray

# /runs: run directories. It exists and belongs to ray, so a new named volume mounted there
# (compose) starts owned by ray, not root; on Kubernetes the pods' fsGroup does the same.
VOLUME /runs

# Token authentication on for every process started from this image (Ray 2.61's default, made explicit).
ENV RAY_AUTH_MODE=token \
    RAY_USAGE_STATS_ENABLED=0
