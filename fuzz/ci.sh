#!/usr/bin/env bash
# CI: every fuzz target for about a minute (FUZZ_SECONDS), so a parser
# regression that crashes on known-bad shapes fails the build. With 10
# targets at 60 s plus one instrumented build this stays under ~14 min on a
# 2-core runner. Installs cargo-fuzz when missing; fails on any crash.
set -euo pipefail
cd "$(dirname "$0")"
seconds=${FUZZ_SECONDS:-60}

if ! cargo fuzz --version >/dev/null 2>&1; then
    cargo install cargo-fuzz --locked
fi

./check_unsafe.sh
export RUSTC_BOOTSTRAP=1
cargo fuzz build -O
./run.sh all "$seconds"
