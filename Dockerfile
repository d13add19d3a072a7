# The autopilot daemon for the boat's industrial PC, installed from its wheel (the same wheel
# `make wheel-check` tests). Build: docker build -t bompc-autopilot .
# Run: deploy/compose.yaml (devices, volumes, host network), or
#   docker run --device /dev/ttyGNSSbow --network host -v /srv/autopilot:/etc/autopilot bompc-autopilot
FROM python:3.11-slim-bookworm AS build
WORKDIR /src
COPY pyproject.toml README.md config.toml ./
COPY autopilot ./autopilot
COPY drivers ./drivers
COPY mpc ./mpc
COPY sitl ./sitl
RUN pip wheel --no-cache-dir --no-deps --wheel-dir /wheels .

FROM python:3.11-slim-bookworm
RUN --mount=type=bind,from=build,source=/wheels,target=/wheels \
    pip install --no-cache-dir /wheels/*.whl
# A non-root user in dialout may open the serial ports of the GNSS receivers and the STM32.
RUN groupadd --gid 1000 autopilot \
    && useradd --create-home --uid 1000 --gid 1000 --groups dialout autopilot \
    && mkdir -p /etc/autopilot /var/lib/autopilot/logs \
    && chown -R autopilot:autopilot /etc/autopilot /var/lib/autopilot
COPY --chown=autopilot:autopilot config.toml /etc/autopilot/config.toml
RUN sed -i 's|^dir = "logs"|dir = "/var/lib/autopilot/logs"|' /etc/autopilot/config.toml
USER 1000:1000
# numba's cache of BOMPC's compiled prediction: the installed package is root's.
ENV NUMBA_CACHE_DIR=/var/lib/autopilot/numba
WORKDIR /var/lib/autopilot
# Healthy while the daemon's control loop has written its status file in the last 5 s.
HEALTHCHECK --interval=10s --timeout=5s --start-period=30s --retries=3 \
    CMD ["autopilot", "health", "--config", "/etc/autopilot/config.toml", "--max-age", "5"]
EXPOSE 14550/udp
ENTRYPOINT ["autopilot"]
CMD ["run", "--config", "/etc/autopilot/config.toml", "--log-format", "json"]
