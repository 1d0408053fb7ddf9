# One image for every role (plant, logger, agents); the role is the container's command.
FROM python:3.11-slim
WORKDIR /app
RUN apt-get update && apt-get install -y --no-install-recommends make && rm -rf /var/lib/apt/lists/*
COPY pyproject.toml README.md Makefile ./
COPY common ./common
COPY agents ./agents
COPY plant ./plant
COPY recorder ./recorder
COPY mission ./mission
COPY scenarios ./scenarios
# the README's install step: `make venv` (a venv with the project installed editable)
RUN make venv
ENV PATH="/app/.venv/bin:${PATH}" PYTHONUNBUFFERED=1
CMD ["formation", "--help"]
