# The dbap supervisor in a container, started the way `make run` starts it: an editable install of
# the package next to its sources, `dbap serve` in the repository root, the SQLite file and run data
# under var/ (here a named volume, see docker-compose.yml).
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app

# torch first and pinned (the project's one exact pin): the CPU build, from PyTorch's CPU index, so
# pip does not pull a multi-GB CUDA build; a local wheel can stand in with --build-arg TORCH_SPEC.
ARG TORCH_SPEC="torch==2.13.0"
ARG TORCH_INDEX="https://download.pytorch.org/whl/cpu"
RUN pip install --index-url "$TORCH_INDEX" "$TORCH_SPEC"

# Dependencies change less often than code: install them from pyproject.toml alone, then the code.
COPY pyproject.toml ./
RUN mkdir -p sim core storage app \
    && touch sim/__init__.py core/__init__.py storage/__init__.py app/__init__.py \
    && pip install -e . \
    && rm -rf sim core storage app
COPY sim sim
COPY core core
COPY storage storage
COPY app app
COPY web web

# var/ holds dbap.sqlite, run work dirs (checkpoints) and the demo cache: the defaults of app/config.py.
RUN mkdir -p var
VOLUME ["/app/var"]
EXPOSE 8000 8080

# Inside a container the server must listen beyond loopback for the published ports to reach it.
CMD ["dbap", "serve", "--host", "0.0.0.0"]
