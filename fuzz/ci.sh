#!/usr/bin/env bash
# CI: every fuzz target for about a minute (FUZZ_SECONDS, default 50), so a parser
# regression that crashes on known-bad shapes fails the build. With 12
# targets at 50 s that is ~9 min of fuzzing plus one instrumented build
# (~13 min cold on 2 cores; cache fuzz/target). Installs cargo-fuzz when
# missing; fails on any crash (run.sh exits non-zero).
set -euo pipefail
cd "$(dirname "$0")"
seconds=${FUZZ_SECONDS:-50}

if ! cargo fuzz --version >/dev/null 2>&1; then
    cargo install cargo-fuzz --locked
fi

./check_unsafe.sh
export RUSTC_BOOTSTRAP=1

# A fixed seed on the fresh corpus seed.sh builds makes the run repeatable:
# what CI fuzzes is a prefix of what `FUZZ_SECONDS=120 fuzz/ci.sh` fuzzed on
# a fresh clone before it was pushed. Open-ended hunting is run.sh's job.
./run.sh all "$seconds" -seed="${FUZZ_SEED:-1}"
