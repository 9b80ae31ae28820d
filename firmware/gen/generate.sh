#!/usr/bin/env bash
# Regenerate the firmware's CAN codec from the DBC (the one source of truth for frames).
# Usage: firmware/gen/generate.sh [OUT_DIR [DBC]]   (defaults: firmware/gen, host/protocol/slipsense.dbc;
# commit the result)
# tests/protocol/test_codec_current.py runs this into a temporary folder and fails if the committed
# slipsense.{c,h} differ. Integer-only code: the firmware has no use for the float helpers.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
out="${1:-$root/firmware/gen}"
dbc="${2:-$root/host/protocol/slipsense.dbc}"
py="${PYTHON:-$root/.venv/bin/python}"
"$py" -m cantools generate_c_source --no-floating-point-numbers \
  --database-name slipsense -o "$out" "$dbc" >/dev/null
