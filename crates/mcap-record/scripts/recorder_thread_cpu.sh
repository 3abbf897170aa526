#!/bin/bash
# One recording bench with the recorder threads' own run time.
#
#   recorder_thread_cpu.sh BIN TAG [bench args...]
#   env: SCANS (200), OUT (./recorder-runs), NOMCAP=1 (no recording: the
#   baseline for latencies), KEEP=1 (keep the MCAP file).
#
# Runs `BIN bench --scans $SCANS --warmup 20 --mcap /tmp/rec-bench-TAG.mcap`
# and reads /proc/PID/task/*/schedstat (run time in ns) of the
# `mcap-record` and `hv-record` threads every 0.5 s; prints one line with
# the bench's recorder row, both threads' last run time before exit and
# the scan end -> subscriber p50 / p99 / max. Thread run time depends
# little on what else the machine runs, so old / new builds interleaved on
# a busy machine still compare (BENCHMARKS.md, "Recorder write path").
set -u
BIN=$1; TAG=$2; shift 2
OUT=${OUT:-./recorder-runs}; mkdir -p "$OUT"
F=/tmp/rec-bench-$TAG.mcap; rm -f "$F"
load0=$(cut -d' ' -f1 /proc/loadavg)
if [ -n "${NOMCAP:-}" ]; then MC=(); else MC=(--mcap "$F"); fi
"$BIN" bench --scans "${SCANS:-200}" --warmup 20 "${MC[@]}" "$@" > "$OUT/$TAG.log" 2>&1 &
PID=$!
declare -A last
while kill -0 $PID 2>/dev/null; do
  for t in /proc/$PID/task/*; do
    c=$(cat "$t/comm" 2>/dev/null)
    case "$c" in mcap-record|hv-record) ;; *) continue ;; esac
    v=$(cut -d' ' -f1 "$t/schedstat" 2>/dev/null)
    [ -n "$v" ] && last[$c]=$v
  done
  sleep 0.5
done
wait $PID
load1=$(cut -d' ' -f1 /proc/loadavg)
line=$(grep "CPU of the recorder threads" "$OUT/$TAG.log" | cut -d'|' -f3)
p99=$(grep "^| scan end → subscriber (other process)" "$OUT/$TAG.log" | cut -d'|' -f3)
echo "$TAG $(date -u +%T) load $load0/$load1 | bench:$line | mcap-record ${last[mcap-record]:-?} ns hv-record ${last[hv-record]:-?} ns | p50/p99/max$p99"
[ -n "${KEEP:-}" ] || rm -f "$F"
