#!/usr/bin/env bash
# Build (once) the micro-VM that gives the tests a real SocketCAN vcan0: a Debian kernel and a small
# initramfs (static busybox, tests/vm/init, and only the kernel modules the VM needs). The kernel is
# fetched with `apt-get download` and unpacked into the cache, never installed into the host's /boot.
#
# Usage: tests/vm/build.sh [--force]   prints the cache directory holding vmlinuz (and vmlinux, the
# same kernel uncompressed for QEMU's PVH boot, where the kernel has it) and initramfs.img
# Environment:
#   SLIPSENSE_VM_CACHE       cache root (default ${XDG_CACHE_HOME:-~/.cache}/slipsense/vm)
#   SLIPSENSE_VM_KERNEL_PKG  kernel package to use (default: what linux-image-amd64 depends on)
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
force=0
case "${1:-}" in
  --force) force=1 ;;
  -h|--help) sed -n '2,11s/^# \{0,1\}//p' "${BASH_SOURCE[0]}"; exit 0 ;;
  "") ;;
  *) echo "build.sh: unknown option '$1' (see --help)" >&2; exit 2 ;;
esac

# Modules the VM loads; their dependencies are resolved from each module's own depends= field.
MODULES=(virtio_pci 9pnet_virtio 9p can can-raw can-dev vcan)

die() { echo "build.sh: $*" >&2; exit 1; }
extract_vmlinux() {  # BZIMAGE OUT: the ELF kernel inside a bzImage's xz payload
  local off
  off=$(LC_ALL=C grep -abo $'\xfd7zXZ' "$1" | head -1 | cut -d: -f1 || true)
  [ -n "$off" ] || return 1
  tail -c +"$((off + 1))" "$1" | xz -dcq --single-stream > "$2.new" || true
  if [ "$(head -c 4 "$2.new" | od -An -tx1 | tr -d ' ')" != 7f454c46 ]; then
    rm -f "$2.new"
    return 1
  fi
  mv "$2.new" "$2"
}
for tool in apt-get apt-cache dpkg-deb flock; do
  command -v "$tool" >/dev/null || die "'$tool' not found (this builder needs a Debian host)"
done
busybox=$(command -v busybox || true)
[ -n "$busybox" ] || die "busybox not found: install busybox-static (scripts/setup.sh does)"
if command -v file >/dev/null && file -b "$busybox" | grep -q 'dynamically linked'; then
  die "$busybox is dynamically linked: install busybox-static"
fi

cache_root=${SLIPSENSE_VM_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/slipsense/vm}
mkdir -p "$cache_root"

# The kernel package: the one the linux-image-amd64 meta-package points at, from the local apt lists.
pkg=${SLIPSENSE_VM_KERNEL_PKG:-}
if [ -z "$pkg" ]; then
  pkg=$(apt-cache depends linux-image-amd64 2>/dev/null |
        awk '$1 == "Depends:" && $2 ~ /^linux-image-[0-9]/ {print $2; exit}')
fi
if [ -z "$pkg" ]; then
  # No apt lists (offline): use the one kernel already cached, if there is exactly one.
  cached=("$cache_root"/*/vmlinuz)
  if [ ${#cached[@]} -ne 1 ] || [ ! -f "${cached[0]}" ]; then
    die "cannot find the kernel package: run 'apt-get update' or set SLIPSENSE_VM_KERNEL_PKG"
  fi
  pkg=linux-image-$(basename "$(dirname "${cached[0]}")")
fi
kver=${pkg#linux-image-}
kver=${kver%-unsigned}
out=$cache_root/$kver
mkdir -p "$out"

exec 9>"$out/.lock"
flock 9   # two runs starting at once build once

# The initramfs is rebuilt when the init script, this builder or busybox change.
stamp=$(cat "$here/init" "${BASH_SOURCE[0]}" "$busybox" | sha256sum | cut -c1-16)
need_initramfs=$force
[ "$(cat "$out/.initramfs.stamp" 2>/dev/null)" = "$stamp" ] && [ -f "$out/initramfs.img" ] ||
  need_initramfs=1

# 1. The kernel and its module tree, unpacked from the .deb (about 70 MB, not kept); the module tree
# (about 400 MB) is deleted once the initramfs holds what it needs, and fetched again if it is needed.
if [ $force -eq 1 ] || [ ! -f "$out/vmlinuz" ] || { [ $need_initramfs -eq 1 ] && [ ! -d "$out/modules" ]; }; then
  echo "build.sh: fetching $pkg" >&2
  tmp=$(mktemp -d "$out/.deb.XXXXXX")
  trap 'rm -rf "$tmp"' EXIT
  (cd "$tmp" && apt-get download -q "$pkg" >/dev/null 2>"$tmp/apt.err") ||
    die "apt-get download $pkg failed: $(tail -1 "$tmp/apt.err")"
  dpkg-deb -x "$tmp"/*.deb "$tmp/root"
  [ -f "$tmp/root/boot/vmlinuz-$kver" ] || die "$pkg has no /boot/vmlinuz-$kver"
  rm -rf "$out/modules" "$out/vmlinux"
  mv "$tmp/root/lib/modules/$kver" "$out/modules"
  mv "$tmp/root/boot/vmlinuz-$kver" "$out/vmlinuz"
  # With a PVH entry QEMU boots the uncompressed ELF directly: that skips the real-mode set-up and
  # the xz decompression, which take most of the time before the kernel runs under TCG.
  if grep -q '^CONFIG_PVH=y' "$tmp/root/boot/config-$kver" && command -v xz >/dev/null; then
    extract_vmlinux "$out/vmlinuz" "$out/vmlinux" ||
      echo "build.sh: could not extract vmlinux; booting the compressed kernel" >&2
  fi
  rm -rf "$tmp"
  trap - EXIT
fi

# 2. The initramfs: busybox, /init and the modules in load order.
if [ $need_initramfs -eq 1 ]; then
  # Module name -> file (names use '_' and '-' interchangeably).
  declare -A path_of=()
  while IFS= read -r f; do
    n=$(basename "$f"); n=${n%%.ko*}; path_of[${n//-/_}]=$f
  done < <(find "$out/modules/kernel" -name '*.ko*')

  # Depth-first: each module after its dependencies, each once.
  declare -A seen=()
  order=()
  visit() {
    local name=${1//-/_} f deps d
    [ -n "${seen[$name]:-}" ] && return 0
    seen[$name]=1
    f=${path_of[$name]:-}
    [ -n "$f" ] || die "module $1 not found in $kver (built in? check $out/modules)"
    case "$f" in *.ko) ;; *) die "module $f is compressed: add a decompressor here" ;; esac
    deps=$(tr '\0' '\n' < "$f" | sed -n 's/^depends=//p' | head -1)
    for d in ${deps//,/ }; do visit "$d"; done
    order+=("$f")
  }
  for m in "${MODULES[@]}"; do visit "$m"; done

  stage=$(mktemp -d "$out/.stage.XXXXXX")
  trap 'rm -rf "$stage"' EXIT
  mkdir -p "$stage"/{bb,modules,proc,sys,dev,run,tmp,mnt}
  cp "$busybox" "$stage/bb/busybox"
  for a in $("$busybox" --list); do [ "$a" = busybox ] || ln -s busybox "$stage/bb/$a"; done
  for f in "${order[@]}"; do
    cp "$f" "$stage/modules/"
    basename "$f" >> "$stage/modules/order"
  done
  install -m 0755 "$here/init" "$stage/init"
  # Uncompressed: TCG decompresses slowly and the archive is only a few MB.
  (cd "$stage" && find . -mindepth 1 | "$busybox" cpio -o -H newc 2>/dev/null) > "$out/initramfs.img.new"
  mv "$out/initramfs.img.new" "$out/initramfs.img"
  rm -rf "$stage"
  trap - EXIT
  echo "$stamp" > "$out/.initramfs.stamp"
  rm -rf "$out/modules"
  echo "build.sh: built $out/initramfs.img (modules: $(basename -a "${order[@]}" | tr '\n' ' '))" >&2
fi
echo "$out"
