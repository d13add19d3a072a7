#!/usr/bin/env bash
# Run the packaged unit under a real systemd, on a machine whose own PID 1 is not systemd
# (a CI runner, a build container), and check what the unit promises:
#   - `autopilot service install` lays out user, folders, config and unit;
#   - Type=notify: active only after READY=1, with every link up (the simulator's ptys);
#   - a hung daemon (SIGSTOP) is killed by the watchdog and restarted;
#   - events reach the journal as JSON with their syslog priority;
#   - a stop is clean and the parameter file persists under ProtectSystem=strict.
# systemd runs as PID 1 of private pid/mount/net/uts/ipc namespaces, with /etc and /var as
# overlays on a tmpfs, its own /dev, /run and /tmp and a read-only /sys: nothing on the
# machine is changed. Needs root, unshare, and Debian's systemd package.
# Usage: deploy/systemd-try.sh VENV (a venv outside any home folder with the wheel installed)
set -euo pipefail
venv="$(cd "${1:?usage: systemd-try.sh VENV}" && pwd)"
# The scratch folder must lie outside /etc, /var, /tmp, /run and /dev (replaced inside).
mkdir -p "$(dirname "$0")/../build"
here="$(mktemp -d "$(cd "$(dirname "$0")/../build" && pwd)/systemd-try.XXXXXX")"
trap 'kill -KILL "$(cat "$here/pid1" 2>/dev/null)" 2>/dev/null || true; sleep 1; rm -rf "$here"' EXIT

cat > "$here/inner.sh" <<EOF
#!/bin/bash
set -euo pipefail
H=$here
V=$venv
EOF
cat >> "$here/inner.sh" <<'EOF'
mkdir -p $H/t && mount -t tmpfs tmpfs $H/t
mount -t proc proc /proc
for d in etc var; do
  mkdir -p $H/t/$d-up $H/t/$d-wk
  mount -t overlay overlay -o lowerdir=/$d,upperdir=$H/t/$d-up,workdir=$H/t/$d-wk /$d
done
mount -t tmpfs tmpfs /run
mount -t tmpfs tmpfs /tmp
mkdir -p $H/t/olddev && mount --bind /dev $H/t/olddev
mount -t tmpfs -o mode=755 tmpfs /dev
for n in null zero full random urandom tty; do touch /dev/$n; mount --bind $H/t/olddev/$n /dev/$n; done
mkdir /dev/pts /dev/shm
mount -t devpts -o newinstance,ptmxmode=0666,mode=620,gid=5 devpts /dev/pts
ln -s pts/ptmx /dev/ptmx
mount -t tmpfs tmpfs /dev/shm
umount -l $H/t/olddev
mount -o remount,bind,ro /sys
ip link set lo up
$V/bin/autopilot service install --python $V/bin/python > $H/install.txt
# The simulator stands in for the boat: its devices on ptys under /var/lib/sitl.
sed -e 's|/tmp/bompc-sitl/logs|/var/log/autopilot|' -e 's|/tmp/bompc-sitl|/var/lib/sitl|g' \
    -e 's|udpin:0.0.0.0:14550|udpin:127.0.0.1:14550|' \
    "$($V/bin/python -c 'import sitl, pathlib; print(pathlib.Path(sitl.__file__).parent / "configs/sim.toml")')" \
    > /etc/autopilot/config.toml
mkdir -p /var/lib/sitl && chown autopilot:autopilot /var/lib/sitl
cat > /etc/systemd/system/sitl-serve.service <<UNIT
[Service]
User=autopilot
ExecStart=$V/bin/sitl serve --config /etc/autopilot/config.toml --link-dir /var/lib/sitl --ptys-file '' --duration 3600
UNIT
cat > /etc/systemd/system/try.target <<UNIT
[Unit]
Wants=sitl-serve.service systemd-journald.service
UNIT
for u in systemd-udevd.service systemd-udev-trigger.service systemd-udevd-control.socket \
         systemd-udevd-kernel.socket systemd-timesyncd.service systemd-networkd.service \
         systemd-resolved.service getty.target console-getty.service; do
  ln -sf /dev/null /etc/systemd/system/$u
done
exec env container=other /lib/systemd/systemd --system --unit=try.target
EOF
chmod +x "$here/inner.sh"
unshare --pid --fork --mount --net --uts --ipc "$here/inner.sh" > "$here/pid1.log" 2>&1 &
outer=$!
for _ in $(seq 50); do
  pid1="$(pgrep -P "$outer" || true)"
  [ -n "$pid1" ] && grep -q systemd "/proc/$pid1/cmdline" 2>/dev/null && break
  sleep 0.2
done
echo "$pid1" > "$here/pid1"
ns() { nsenter -t "$pid1" -m -p -n -u -i "$@"; }
fail() { echo "systemd-try: FAIL: $*"; ns journalctl --no-pager -n 30 -o cat 2>/dev/null || cat "$here/pid1.log"; exit 1; }
prop() { ns systemctl show -p "$1" --value autopilot; }
for _ in $(seq 60); do ns systemctl is-active -q sitl-serve 2>/dev/null && break; sleep 1; done
cat "$here/install.txt"

# 1. Ready only with every link up.
ns systemctl start autopilot || fail "systemctl start autopilot"
status="$(prop StatusText)"
[ "$status" = "links up: gnss_bow, gnss_stern, stm32, target" ] || fail "status at READY: $status"
echo "systemd-try: started, Type=notify READY=1 with STATUS=$status"

# 2. A hung daemon: the watchdog kills it, Restart=on-failure brings it back.
first="$(prop MainPID)"
ns kill -STOP "$first"
for _ in $(seq 60); do
  [ "$(prop NRestarts)" = 1 ] && [ "$(prop ActiveState)" = active ] && break; sleep 1
done
[ "$(prop NRestarts)" = 1 ] || fail "no restart after SIGSTOP"
journal() { ns journalctl -u autopilot --no-pager -o cat "$@"; }
journal | grep "Watchdog timeout (limit 10s)" > /dev/null || fail "no watchdog timeout in the journal"
echo "systemd-try: SIGSTOP'd pid $first: watchdog timeout, restarted as pid $(prop MainPID)"

# 3. The boat's devices go away: the links drop, STATUS says so, the journal has the
#    daemon's warnings as JSON at warning priority (journalctl -p).
ns systemctl stop sitl-serve
for _ in $(seq 20); do [ "$(prop StatusText)" = "links up: none; down: gnss_bow, gnss_stern, stm32, target" ] && break; sleep 0.5; done
[ "$(prop StatusText)" = "links up: none; down: gnss_bow, gnss_stern, stm32, target" ] \
  || fail "status after the devices went: $(prop StatusText)"
echo "systemd-try: devices gone: STATUS=$(prop StatusText)"
line="$(journal -t autopilot -p warning | sed -n 1p)"
echo "$line" | "$venv/bin/python" -c 'import json,sys; assert json.loads(sys.stdin.read())["level"] == "warning"' \
  || fail "journalctl -p warning: $line"
echo "systemd-try: journalctl -p warning: $(echo "$line" | cut -c1-90)..."

# 4. A clean stop; the parameter file persists in the read-only-elsewhere file system.
ns systemctl stop autopilot
[ "$(prop Result)" = success ] && [ "$(prop ExecMainStatus)" = 0 ] || fail "stop: $(prop Result)"
ns test -f /etc/autopilot/config.params.json || fail "no parameter file after the stop"
journal | grep '"event": "safe_state"' > /dev/null || fail "no safe_state"
echo "systemd-try: stopped cleanly (safe_state logged, /etc/autopilot/config.params.json written)"
echo "systemd-try: $(ns systemd-analyze security autopilot --no-pager 2>&1 | tail -1)"
echo "systemd-try: all checks hold"
