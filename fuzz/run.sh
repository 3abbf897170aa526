#!/usr/bin/env bash
# Fuzzes one target, or every target, for a bounded time each.
#
#   fuzz/run.sh TARGET SECONDS     # one target
#   fuzz/run.sh all SECONDS        # every target in turn
#
# Seeds the corpora first (fuzz/seed.sh). cargo-fuzz needs nightly compiler
# features; RUSTC_BOOTSTRAP=1 enables them on the stable toolchain. Exits
# non-zero on the first crash, leak, timeout or out-of-memory; the input is
# saved under fuzz/artifacts/TARGET/ (reproduce: cargo fuzz run -O TARGET FILE).
# Extra arguments after SECONDS go to libFuzzer (e.g. -runs=10000000).
set -euo pipefail
cd "$(dirname "$0")"

if [ $# -lt 2 ]; then
    echo "usage: fuzz/run.sh TARGET|all SECONDS [libFuzzer args...]" >&2
    exit 2
fi
target=$1
seconds=$2
shift 2
export RUSTC_BOOTSTRAP=1

if ! cargo fuzz --version >/dev/null 2>&1; then
    echo "cargo-fuzz missing: cargo install cargo-fuzz" >&2
    exit 2
fi

if [ "$target" = all ]; then
    targets=$(cargo fuzz list)
else
    targets=$target
fi

./seed.sh >/dev/null
# Build once, then run the binaries: `cargo fuzz run` per target would
# rebuild whenever a source changed in between.
if [ "$target" = all ]; then
    cargo fuzz build -O
else
    cargo fuzz build -O "$target"
fi
bin=target/$(rustc -vV | sed -n 's/^host: //p')/release
for t in $targets; do
    echo "== $t: ${seconds}s"
    mkdir -p "artifacts/$t"
    # -rss_limit_mb: the parsers must not need more than this for any input.
    # -timeout: one input taking seconds is a hang in a parser.
    # -max_len: whole pcaps and JPEGs are spliced from shorter pieces; 64 kB
    # covers a JPEG of the demo size and a capture of dozens of packets.
    "$bin/$t" "corpus/$t" -artifact_prefix="artifacts/$t/" \
        -max_total_time="$seconds" -max_len=65536 -rss_limit_mb=2048 -timeout=10 \
        -print_final_stats=1 "$@"
done
