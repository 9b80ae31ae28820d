#!/usr/bin/env bash
# Idempotent set-up: Debian packages the project needs (only those missing), then .venv with the
# pinned Python dependencies and slipsense itself installed in editable mode.
set -euo pipefail
cd "$(dirname "$0")/.."

DEB_PACKAGES=(
  gcc-arm-none-eabi libnewlib-arm-none-eabi binutils-arm-none-eabi
  qemu-system-arm can-utils libcmocka-dev cmake pkg-config
  clang llvm cppcheck libclang-rt-14-dev  # libFuzzer + sanitizer runtimes (only a Recommends of clang)
  clang-format  # make lint: the C style of .clang-format
  qemu-system-x86 busybox-static xz-utils  # tests/vm: the micro-VM with a real vcan0
)
missing=()
for p in "${DEB_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${missing[*]}"
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv"
  "$PY" -m venv .venv
fi
stamp=.venv/.requirements.sha
want=$(cat requirements.txt pyproject.toml | sha256sum | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "setup: installing pinned Python dependencies (torch is large: a minute or two)"
  .venv/bin/pip install -q -r requirements.txt
  .venv/bin/pip install -q --no-deps -e .
  echo "$want" > "$stamp"
fi
echo "setup: ok"
