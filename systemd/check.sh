#!/bin/sh
# CI check of the unit's sandboxing: `systemd-analyze security` must rate
# systemd/hydraview.service, and the units systemd/install.sh generates
# from it, at an exposure of 1.5 or less (0 = locked down, 10 =
# unprotected). Installs systemd's analyzer if missing (Debian).
#   bash systemd/check.sh              the shipped unit, then install.sh into a temporary
#                                      DESTDIR with the shipped config and with one that sets
#                                      no sensor; builds the debug binary unless HYDRAVIEW_BIN
#                                      names one
#   bash systemd/check.sh unit-file    that unit only
set -eu

here=$(cd "$(dirname "$0")" && pwd)
repo=$(dirname "$here")
limit=1.5

if ! command -v systemd-analyze >/dev/null 2>&1; then
    echo "check.sh: systemd-analyze missing; installing the systemd package" >&2
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends systemd >/dev/null
fi

check_unit() {
    unit=$1
    # Syntax: unknown or misspelt settings are errors (a missing binary is
    # not: the unit names the installed path).
    verify=$(systemd-analyze verify "$unit" 2>&1 | grep -v "is not executable" || true)
    if [ -n "$verify" ]; then
        echo "check.sh: systemd-analyze verify $unit:" >&2
        echo "$verify" >&2
        exit 1
    fi
    report=$(systemd-analyze security --offline=yes "$unit" 2>&1) || {
        echo "$report" >&2
        echo "check.sh: systemd-analyze security failed" >&2
        exit 1
    }
    score=$(printf '%s\n' "$report" | sed -n 's/.*Overall exposure level for [^:]*: \([0-9.]*\).*/\1/p')
    if [ -z "$score" ]; then
        printf '%s\n' "$report" >&2
        echo "check.sh: no overall exposure level in the report" >&2
        exit 1
    fi
    printf '%s\n' "$report" | grep -E '✗' || true
    if awk -v s="$score" -v l="$limit" 'BEGIN { exit !(s + 0 <= l + 0) }'; then
        echo "check.sh: $unit exposure $score <= $limit: ok"
    else
        echo "check.sh: $unit exposure $score > $limit" >&2
        exit 1
    fi
}

if [ $# -gt 0 ]; then
    check_unit "$1"
    exit 0
fi

check_unit "$here/hydraview.service"

bin=${HYDRAVIEW_BIN:-}
if [ -z "$bin" ]; then
    (cd "$repo" && cargo build -q --bin hydraview)
    bin=${CARGO_TARGET_DIR:-$repo/target}/debug/hydraview
fi
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

# The shipped config: the unit allows loopback and the configured sensor.
DESTDIR="$tmp/shipped" sh "$here/install.sh" "$bin" >/dev/null
unit="$tmp/shipped/etc/systemd/system/hydraview.service"
sensor=$(sed -n 's/^sensor *= *"\([^"]*\)".*/\1/p' "$repo/config/hydraview.toml")
grep -qx "IPAddressAllow=localhost $sensor" "$unit" || {
    echo "check.sh: generated unit does not allow the configured sensor $sensor:" >&2
    grep IPAddress "$unit" >&2
    exit 1
}
check_unit "$unit"

# No sensor set: the unit is open to any address, and still scores.
mkdir -p "$tmp/open/etc/hydraview"
sed 's/^sensor *=.*//' "$repo/config/hydraview.toml" > "$tmp/open/etc/hydraview/hydraview.toml"
cp "$repo/config/rig.toml" "$tmp/open/etc/hydraview/"
DESTDIR="$tmp/open" sh "$here/install.sh" "$bin" >/dev/null 2>"$tmp/open.err"
grep -q "warning: lidar_input.sensor is not set" "$tmp/open.err" || {
    cat "$tmp/open.err" >&2
    echo "check.sh: no warning for a config without a sensor" >&2
    exit 1
}
check_unit "$tmp/open/etc/systemd/system/hydraview.service"
