#!/usr/bin/env bash
# Decode rate of HydraView's velodyne driver next to velodyne-decoder 3.1.0,
# measured in the same run on the same captures, interleaved so that both see
# the same machine load. velodyne-decoder goes into a scratch venv; it is no
# dependency of HydraView.
set -euo pipefail
cd "$(dirname "$0")/../.."
venv=${VENV:-/tmp/hydraview-vd-venv}
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install -q velodyne-decoder==3.1.0 numpy
fi
cargo build --release -q -p velodyne --example decode_rate
data=../shared/data/velodyne
uptime
for round in 1 2 3; do
    for f in vlp16_strongest hdl32e_strongest; do
        echo "hydraview  $(./target/release/examples/decode_rate "$data/$f.pcap" 300)"
        echo "vd-3.1.0   $("$venv/bin/python" benches/compare/velodyne_decoder_rate.py "$data/$f.pcap")"
    done
done
uptime
