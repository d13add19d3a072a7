# The autopilot on the boat's computer as a container, the alternative to the systemd
# service (`autopilot service install`). Start: docker compose -f deploy/compose.yaml up -d
#
# Before: the udev rules of `autopilot devices --udev` installed on the host, so the three
# names below exist; /srv/autopilot/config.toml written (the image's config.toml is the
# sample) and /srv/autopilot owned by uid 1000 (the image's user), which also keeps the
# parameter file and the logs there.
services:
  autopilot:
    build: ..
    image: bompc-autopilot:0.1.0
    restart: unless-stopped
    # MAVLink to ground stations over UDP and AIS/radar sentences arrive on the host's own
    # interfaces and ports (udpin:0.0.0.0:14550, udpin:0.0.0.0:10110 in config.toml).
    network_mode: host
    devices:
      - /dev/ttyGNSSbow:/dev/ttyGNSSbow
      - /dev/ttyGNSSstern:/dev/ttyGNSSstern
      - /dev/ttySTM32:/dev/ttySTM32
    # A device node is passed in as it was at start: after a USB replug the container must
    # restart to see the new node (the systemd service needs no restart).
    volumes:
      - /srv/autopilot:/etc/autopilot
      - /srv/autopilot/logs:/var/lib/autopilot/logs
    command: ["run", "--config", "/etc/autopilot/config.toml", "--log-format", "json"]
    # SIGTERM: the daemon sends the HOLD setpoint, saves its parameters and exits.
    stop_signal: SIGTERM
    stop_grace_period: 15s
    logging:
      driver: journald
      options:
        tag: autopilot
