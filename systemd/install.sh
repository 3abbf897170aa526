#!/bin/sh
# Installs the HydraView daemon as a systemd service:
#   sudo systemd/install.sh [path/to/hydraview]   (default: target/release/hydraview)
# Then: edit /etc/hydraview/hydraview.toml and rig.toml, and
#   sudo systemctl enable --now hydraview
# Re-running it upgrades the binary and unit and keeps an edited config.
set -eu

here=$(cd "$(dirname "$0")" && pwd)
repo=$(dirname "$here")
bin=${1:-$repo/target/release/hydraview}
prefix=${PREFIX:-/usr/local}

if [ "$(id -u)" -ne 0 ]; then
    echo "install.sh: run as root (sudo $0)" >&2
    exit 1
fi
if [ ! -x "$bin" ]; then
    echo "install.sh: no executable $bin; build it first: cargo build --release" >&2
    exit 1
fi

install -D -m 0755 "$bin" "$prefix/bin/hydraview"
install -D -m 0644 "$here/hydraview.sysusers.conf" /usr/lib/sysusers.d/hydraview.conf
install -D -m 0644 "$here/hydraview.tmpfiles.conf" /usr/lib/tmpfiles.d/hydraview.conf
systemd-sysusers /usr/lib/sysusers.d/hydraview.conf
systemd-tmpfiles --create /usr/lib/tmpfiles.d/hydraview.conf

# Config: never overwrite what the operator edited.
install -d -m 0755 /etc/hydraview
for f in hydraview.toml rig.toml; do
    if [ -e "/etc/hydraview/$f" ]; then
        echo "install.sh: keeping /etc/hydraview/$f (new version: /etc/hydraview/$f.dist)"
        install -m 0644 "$repo/config/$f" "/etc/hydraview/$f.dist"
    else
        install -m 0644 "$repo/config/$f" "/etc/hydraview/$f"
    fi
done
install -D -m 0644 "$repo/docs/systemd.md" /usr/share/doc/hydraview/systemd.md

unit=/etc/systemd/system/hydraview.service
sed "s|/usr/local/bin/hydraview|$prefix/bin/hydraview|" "$here/hydraview.service" > "$unit"
chmod 0644 "$unit"
# Not booted with systemd (a container, an image being built): nothing to reload.
if [ -d /run/systemd/system ]; then
    systemctl daemon-reload
fi

# A wrong config fails here, not at boot.
runuser -u hydraview -- "$prefix/bin/hydraview" run --config /etc/hydraview/hydraview.toml --check

echo "installed. start with: systemctl enable --now hydraview"
echo "status:  systemctl status hydraview; logs: journalctl -u hydraview -f"
