#!/usr/bin/env bash
# Build the libFuzzer harnesses (build/fuzz) and run each for FUZZ_SECONDS (default 60), one
# process each (no -jobs/-workers: libFuzzer's default single in-process worker). New inputs go to build/fuzz/corpus/<harness>/; the committed seeds
# (firmware/fuzz/corpus/<harness>/) are read, never written. A crash, sanitizer report, broken
# invariant or hang (-timeout) stops with the input saved as build/fuzz/artifacts/<harness>/.
# Usage: firmware/fuzz/run.sh [harness...]     (default: all five)
set -euo pipefail
cd "$(dirname "$0")/../.."
SECONDS_EACH=${FUZZ_SECONDS:-60}
HARNESSES=("$@")
[ ${#HARNESSES[@]} -gt 0 ] || HARNESSES=(can_rx contact mlp msgpack selfcal)

cmake -S firmware/fuzz -B build/fuzz -DCMAKE_C_COMPILER=clang >/dev/null
cmake --build build/fuzz -j 2 >/dev/null
for h in "${HARNESSES[@]}"; do
  mkdir -p "build/fuzz/corpus/$h" "build/fuzz/artifacts/$h"
  echo "fuzz_$h: ${SECONDS_EACH} s"
  "build/fuzz/fuzz_$h" "build/fuzz/corpus/$h" "firmware/fuzz/corpus/$h" \
    -max_total_time="$SECONDS_EACH" -max_len=512 -timeout=10 \
    -artifact_prefix="build/fuzz/artifacts/$h/" -print_final_stats=1 >"build/fuzz/$h.log" 2>&1 \
    && rc=0 || rc=$?
  grep -E '^stat::(number_of_executed_units|average_exec_per_sec)' "build/fuzz/$h.log" || true
  if [ "$rc" -ne 0 ] || [ -n "$(ls -A "build/fuzz/artifacts/$h")" ]; then
    tail -n 40 "build/fuzz/$h.log" >&2
    echo "fuzz_$h: FAILED (exit $rc), log build/fuzz/$h.log, inputs in build/fuzz/artifacts/$h/" >&2
    exit 1
  fi
done
