# CPU image: installs ev2hands and runs the test suite by default.
#   docker build -t ev2hands .
#   docker run --rm ev2hands                      # make test
#   docker run --rm ev2hands make demo            # demo renders into /app/demo_output
FROM python:3.11-slim

ARG TORCH_VERSION=2.13.0
# The CPU wheel index keeps the image small; pass a CUDA index for a GPU image.
ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu

RUN apt-get update \
    && apt-get install -y --no-install-recommends make git libgomp1 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /app
RUN python -m venv /app/.venv \
    && /app/.venv/bin/python -m pip install --no-cache-dir "torch==${TORCH_VERSION}" --index-url "${TORCH_INDEX_URL}"
COPY pyproject.toml README.md Makefile ./
COPY src ./src
COPY conf ./conf
RUN /app/.venv/bin/python -m pip install --no-cache-dir -e ".[dev]" && touch /app/.venv/.ev2hands-installed
COPY tests ./tests
COPY benchmarks ./benchmarks
COPY docs ./docs
COPY notebooks ./notebooks

ENV PATH="/app/.venv/bin:${PATH}" WANDB_MODE=offline
CMD ["make", "test"]
