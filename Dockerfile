# One image for every role (plant, logger, agents, the router stand-in); the role is the
# container's command.  Two stages: the build stage installs the package into a venv, the
# runtime stage carries that venv and the scenarios, no compiler, no dev extras, no tests.
FROM python:3.11-slim AS build
WORKDIR /src
COPY pyproject.toml README.md ./
COPY common ./common
COPY runtime ./runtime
COPY agents ./agents
COPY plant ./plant
COPY recorder ./recorder
COPY mission ./mission
COPY lab ./lab
COPY quad_formation ./quad_formation
COPY docker/slim_venv.py /tmp/
RUN python -m venv /opt/venv \
 && /opt/venv/bin/pip install --no-cache-dir --quiet --upgrade pip \
 && /opt/venv/bin/pip install --no-cache-dir --quiet . \
 && find /opt/venv -name __pycache__ -prune -exec rm -rf {} + \
 && python /tmp/slim_venv.py /opt/venv

FROM python:3.11-slim
COPY --from=build /opt/venv /opt/venv
COPY scenarios /app/scenarios
WORKDIR /app
# the scenarios beside the package, where common.scenario looks for paper.toml
RUN ln -s /app/scenarios "$(/opt/venv/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')/scenarios"
# the user every command runs as (mission/container.py picks it, then drops root)
RUN groupadd --gid 10001 formation \
 && useradd --uid 10001 --gid 10001 --no-create-home --home-dir /nonexistent --shell /usr/sbin/nologin formation
ENV PATH="/opt/venv/bin:${PATH}" PYTHONUNBUFFERED=1
# Started as root only to hand /pki (the pki service's) and /runs to that user; the command
# itself never runs as root
ENTRYPOINT ["formation-entrypoint"]
CMD ["formation", "--help"]
