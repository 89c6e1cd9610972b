# The project image: the rlformulate package with the servers' commands (prefect, mlflow, dask).
# Installed as the README installs it: torch 2.13.0 (CPU) first, then the package.
FROM python:3.11-slim-bookworm

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PREFECT_HOME=/app/outputs/.prefect \
    PREFECT_SERVER_ANALYTICS_ENABLED=false

WORKDIR /app

# torch first, pinned: a looser pin (or none) would pull a multi-GB CUDA build
RUN pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu

COPY pyproject.toml README.md ./
COPY src ./src
COPY flows ./flows
COPY tasks ./tasks
RUN pip install '.[dask,auth]'
# Dask workers keep glibc's malloc defaults (docker/dask.yaml says why)
COPY docker/dask.yaml /etc/dask/rlformulate.yaml

# configs and deployments: the worker runs flows/scheduled.py with paths relative to /app
COPY configs ./configs
COPY prefect.yaml ./

RUN useradd --create-home --uid 1000 rlformulate && mkdir -p /app/outputs && chown -R rlformulate /app/outputs
USER rlformulate

CMD ["rlformulate", "--help"]
