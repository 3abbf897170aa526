#!/bin/sh
# Installs the HydraView daemon as a systemd service:
#   sudo systemd/install.sh [path/to/hydraview]   (default: target/release/hydraview)
# Then: edit /etc/hydraview/hydraview.toml and rig.toml, re-run it (the
# unit's network allow list and the receive-buffer sysctl follow the
# config), and
#   sudo systemctl enable --now hydraview
# Re-running it upgrades the binary and unit and keeps an edited config.
#
# DESTDIR=/some/dir installs into that tree instead (no root needed; no
# user, tmpfiles, sysctl or systemd calls): how systemd/check.sh and the
# tests look at the generated unit. A config already at
# $DESTDIR/etc/hydraview/ is kept and used, as on a real host.
set -eu

here=$(cd "$(dirname "$0")" && pwd)
repo=$(dirname "$here")
bin=${1:-$repo/target/release/hydraview}
prefix=${PREFIX:-/usr/local}
dest=${DESTDIR:-}

if [ -z "$dest" ] && [ "$(id -u)" -ne 0 ]; then
    echo "install.sh: run as root (sudo $0), or set DESTDIR to install into a directory" >&2
    exit 1
fi
if [ ! -x "$bin" ]; then
    echo "install.sh: no executable $bin; build it first: cargo build --release" >&2
    exit 1
fi

install -D -m 0755 "$bin" "$dest$prefix/bin/hydraview"
install -D -m 0644 "$here/hydraview.sysusers.conf" "$dest/usr/lib/sysusers.d/hydraview.conf"
install -D -m 0644 "$here/hydraview.tmpfiles.conf" "$dest/usr/lib/tmpfiles.d/hydraview.conf"
if [ -z "$dest" ]; then
    systemd-sysusers /usr/lib/sysusers.d/hydraview.conf
    systemd-tmpfiles --create /usr/lib/tmpfiles.d/hydraview.conf
fi

# Config: never overwrite what the operator edited.
install -d -m 0755 "$dest/etc/hydraview"
for f in hydraview.toml rig.toml; do
    if [ -e "$dest/etc/hydraview/$f" ]; then
        echo "install.sh: keeping $dest/etc/hydraview/$f (new version: $dest/etc/hydraview/$f.dist)"
        install -m 0644 "$repo/config/$f" "$dest/etc/hydraview/$f.dist"
    else
        install -m 0644 "$repo/config/$f" "$dest/etc/hydraview/$f"
    fi
done
install -D -m 0644 "$repo/docs/systemd.md" "$dest/usr/share/doc/hydraview/systemd.md"

# What the host must allow, as the daemon reads its config (its defaults
# included): the LiDAR's address and the receive buffer it asks for.
config="$dest/etc/hydraview/hydraview.toml"
settings=$("$bin" run --config "$config" --host-settings) || {
    echo "install.sh: $config does not load (see above); fix it and re-run" >&2
    exit 1
}
sensor=$(printf '%s\n' "$settings" | sed -n 's/^sensor=//p')
recv=$(printf '%s\n' "$settings" | sed -n 's/^recv_buffer_bytes=//p')

# The unit accepts IP traffic from loopback (replays, the Foxglove tunnel)
# and the sensor only. No sensor configured: any address, with a warning.
if [ -n "$sensor" ]; then
    allow="IPAddressAllow=localhost $sensor"
else
    echo "install.sh: warning: lidar_input.sensor is not set in $config: the unit" \
        "accepts IP traffic from any address; set it to the LiDAR's address and re-run" >&2
    allow="IPAddressAllow=any"
fi
unit="$dest/etc/systemd/system/hydraview.service"
install -d -m 0755 "$(dirname "$unit")"
sed -e "s|/usr/local/bin/hydraview|$prefix/bin/hydraview|" \
    -e "s|^IPAddressAllow=.*|$allow|" \
    "$here/hydraview.service" > "$unit"
chmod 0644 "$unit"
grep -q "^$allow\$" "$unit" || {
    echo "install.sh: $here/hydraview.service has no IPAddressAllow= line to set" >&2
    exit 1
}

# The kernel caps SO_RCVBUF at net.core.rmem_max (the daemon has no
# CAP_NET_ADMIN for SO_RCVBUFFORCE, docs/systemd.md says why), so raise it
# to the buffer asked for. Never lowered: another service may need more.
sysctl_conf="$dest/etc/sysctl.d/60-hydraview.conf"
if [ -n "$recv" ]; then
    install -d -m 0755 "$(dirname "$sysctl_conf")"
    current=0
    if [ -z "$dest" ] && [ -r /proc/sys/net/core/rmem_max ]; then
        current=$(cat /proc/sys/net/core/rmem_max)
    fi
    if [ "$current" -gt "$recv" ]; then
        rmem=$current
    else
        rmem=$recv
    fi
    {
        echo "# Installed by HydraView's systemd/install.sh: lidar_input.recv_buffer_bytes"
        echo "# of ${config#"$dest"} is $recv; the kernel grants at most rmem_max."
        echo "net.core.rmem_max = $rmem"
    } > "$sysctl_conf"
    chmod 0644 "$sysctl_conf"
    if [ -z "$dest" ]; then
        sysctl -q -p "$sysctl_conf"
    fi
else
    echo "install.sh: the LiDAR input is not a UDP socket: no receive-buffer sysctl"
fi

# Not booted with systemd (a container, an image being built): nothing to reload.
if [ -z "$dest" ] && [ -d /run/systemd/system ]; then
    systemctl daemon-reload
fi

if [ -n "$dest" ]; then
    "$dest$prefix/bin/hydraview" run --config "$config" --check
    echo "installed into $dest"
    exit 0
fi
# A wrong config fails here, not at boot.
runuser -u hydraview -- "$prefix/bin/hydraview" run --config /etc/hydraview/hydraview.toml --check

echo "installed. start with: systemctl enable --now hydraview"
echo "status:  systemctl status hydraview; logs: journalctl -u hydraview -f"
