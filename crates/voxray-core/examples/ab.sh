#!/usr/bin/env bash
# Interleaved A/B of profiling binaries (time_dvr, time_mc, time_raw builds of two commits):
# runs every binary ROUNDS times in turn with the same arguments and prints each one's
# minimum of the "min X ms" its runs report. On a shared, noisy machine only numbers from one
# interleaved run compare.
#
#   ab.sh ROUNDS "ARGS" BINARY...      e.g.
#   cargo build --release --example time_dvr -p voxray-core && cp target/release/examples/time_dvr /tmp/a
#   (change, rebuild, copy to /tmp/b)
#   REPS=5 ab.sh 4 "/tmp/engine.raw 256 256 128 faint flat 1" /tmp/a /tmp/b
#
# REPS (runs per call) is passed through to the binaries.
set -euo pipefail
if [ $# -lt 3 ]; then
    sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'
    exit 2
fi
rounds=$1
args=$2
shift 2
declare -A best
for _ in $(seq "$rounds"); do
    for bin in "$@"; do
        # shellcheck disable=SC2086  # ARGS is a list of words on purpose
        line=$("$bin" $args 2>/dev/null | grep -o 'min [0-9.]* ms' | tail -1)
        value=${line//[!0-9.]/}
        if [ -z "$value" ]; then
            echo "ab.sh: $bin printed no 'min X ms'" >&2
            exit 1
        fi
        if [ -z "${best[$bin]:-}" ] || awk -v a="$value" -v b="${best[$bin]}" 'BEGIN { exit !(a < b) }'; then
            best[$bin]=$value
        fi
    done
done
for bin in "$@"; do
    echo "$bin: ${best[$bin]} ms"
done
