#!/bin/sh
# CI check of the unit's sandboxing: `systemd-analyze security` must rate
# systemd/hydraview.service at an exposure of 1.5 or less (0 = locked down,
# 10 = unprotected). Installs systemd's analyzer if missing (Debian).
#   bash systemd/check.sh [unit-file]     (default: systemd/hydraview.service)
set -eu

here=$(cd "$(dirname "$0")" && pwd)
unit=${1:-$here/hydraview.service}
limit=1.5

if ! command -v systemd-analyze >/dev/null 2>&1; then
    echo "check.sh: systemd-analyze missing; installing the systemd package" >&2
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends systemd >/dev/null
fi

# Syntax: unknown or misspelt settings are errors (a missing binary is not:
# the unit names the installed path).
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
    echo "check.sh: $(basename "$unit") exposure $score <= $limit: ok"
else
    echo "check.sh: $(basename "$unit") exposure $score > $limit" >&2
    exit 1
fi
