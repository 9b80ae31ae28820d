#!/usr/bin/env bash
# Run a command inside the slipsense micro-VM, where vcan0 is a real SocketCAN interface.
#
# Usage: tests/vm/run.sh [options] [--] CMD [ARG...]
#   -t, --timeout SECONDS  kill the VM after SECONDS of wall time (default 300; exit status 124)
#   -w, --rw DIR           share host DIR read-write at the same path (repeatable; created if missing)
#   -c, --vcan NAME        create and set up vcan interface NAME (repeatable; default: vcan0 only)
#   -e, --env NAME=VALUE   set an environment variable for CMD (repeatable)
#   -m, --mem MIB          guest memory in MiB (default 1024)
#   -s, --smp N            guest CPUs (default 1: under TCG on a busy 2-core host, 2 is slower)
#   -v, --console          also copy the VM's serial console (kernel and init messages) to stderr
#   -h, --help             this text
# Inside the VM the checkout is at the same path as here (read-only), and so are /usr, /etc and the
# Python install the checkout's .venv points at (read-only); /tmp is a tmpfs; CMD runs from the
# current directory (or the checkout's root if that is not shared), with stdin empty.
# CMD's stdout and stderr are printed here, on stdout and stderr, after the VM has powered off, and
# run.sh exits with CMD's exit status; 124 if the timeout killed the VM, 125 if the VM itself failed
# (its console log is printed on stderr).
# Environment: SLIPSENSE_VM_ACCEL (tcg, the default, or kvm; KVM hangs on this project's machines),
# SLIPSENSE_VM_CPU (TCG CPU model, default max,la57=off), SLIPSENSE_VM_CACHE (see build.sh),
# SLIPSENSE_VM_TIMES=1 (print the boot-to-power-off time on stderr).
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd -P)
repo=$(cd "$here/../.." && pwd -P)
usage() { sed -n '2,22s/^# \{0,1\}//p' "${BASH_SOURCE[0]}"; }
die() { echo "run.sh: $*" >&2; exit 125; }

timeout_s=300 mem=1024 smp=1 console=0
rw=() vcan=() envs=()
need_value() { [ $# -ge 2 ] || die "option $1 needs a value (see --help)"; }
while [ $# -gt 0 ]; do
  case "$1" in
    -t|--timeout) need_value "$@"; timeout_s=$2; shift 2 ;;
    -w|--rw) need_value "$@"; rw+=("$2"); shift 2 ;;
    -c|--vcan) need_value "$@"; vcan+=("$2"); shift 2 ;;
    -e|--env) need_value "$@"; envs+=("$2"); shift 2 ;;
    -m|--mem) need_value "$@"; mem=$2; shift 2 ;;
    -s|--smp) need_value "$@"; smp=$2; shift 2 ;;
    -v|--console) console=1; shift ;;
    -h|--help) usage; exit 0 ;;
    --) shift; break ;;
    -*) die "unknown option '$1' (see --help)" ;;
    *) break ;;
  esac
done
[ $# -gt 0 ] || die "no command given (see --help)"
[[ $timeout_s =~ ^[1-9][0-9]*$ ]] || die "--timeout must be a positive whole number of seconds, got '$timeout_s'"
[[ $mem =~ ^[1-9][0-9]*$ ]] || die "--mem must be a positive whole number of MiB, got '$mem'"
[[ $smp =~ ^[1-9][0-9]*$ ]] || die "--smp must be a positive whole number, got '$smp'"
[ ${#vcan[@]} -gt 0 ] || vcan=(vcan0)
for ifc in "${vcan[@]}"; do
  [[ $ifc =~ ^[A-Za-z][A-Za-z0-9_.-]{0,14}$ ]] || die "--vcan: '$ifc' is not a valid interface name"
done
# The mounts file is split on blanks and QEMU's -fsdev options on commas.
for d in "$repo" "${rw[@]}"; do
  case "$d" in *[[:space:],]*) die "cannot share '$d': a shared path may not contain blanks or commas" ;; esac
done
for kv in "${envs[@]}"; do
  [[ $kv =~ ^[A-Za-z_][A-Za-z0-9_]*= ]] || die "--env: '$kv' is not NAME=VALUE"
done
command -v qemu-system-x86_64 >/dev/null ||
  die "qemu-system-x86_64 not found: install qemu-system-x86 (scripts/setup.sh does)"

vmdir=$("$here/build.sh") || die "building the VM failed (see above)"

ctl=$(mktemp -d "${TMPDIR:-/tmp}/slipsense-vm.XXXXXX")
qemu_pid=
# shellcheck disable=SC2317  # called by the trap
cleanup() {
  if [ -n "$qemu_pid" ]; then kill "$qemu_pid" 2>/dev/null || true; fi
  rm -rf "$ctl"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

# The shares: system folders, the Python install, the checkout, then the caller's writable folders.
fsargs=()
n=0
share() {  # share HOST_DIR GUEST_PATH ro|rw
  local ro=""
  [ "$3" = ro ] && ro=",readonly=on"
  fsargs+=(-fsdev "local,id=fs$n,path=$1,security_model=none$ro"
           -device "virtio-9p-pci,fsdev=fs$n,mount_tag=s$n")
  echo "s$n $2 $3" >> "$ctl/mounts"
  n=$((n + 1))
}
: > "$ctl/mounts"
for top in /bin /sbin /lib /lib32 /lib64 /libx32; do
  if [ -L "$top" ]; then echo "link $top $(readlink "$top")" >> "$ctl/mounts"
  elif [ -d "$top" ]; then share "$top" "$top" ro
  fi
done
share /usr /usr ro
share /etc /etc ro
shared=(/usr "$repo")
if [ -e "$repo/.venv/bin/python" ]; then
  # The venv's interpreter lives in its base prefix (e.g. a pyenv version): share that too.
  pyprefix=$(dirname "$(dirname "$(readlink -f "$repo/.venv/bin/python")")")
  case "$pyprefix/" in
    /usr/*|"$repo"/*) ;;
    *) share "$pyprefix" "$pyprefix" ro; shared+=("$pyprefix") ;;
  esac
fi
share "$repo" "$repo" ro
for d in "${rw[@]}"; do
  mkdir -p "$d" || die "--rw: cannot create '$d'"
  d=$(cd "$d" && pwd -P)
  share "$d" "$d" rw
  shared+=("$d")
done
printf '%s\n' "${vcan[@]}" > "$ctl/vcan"

cwd=$repo
here_now=$(pwd -P)
for s in "${shared[@]}"; do
  case "$here_now/" in "$s"/*) cwd=$here_now ;; esac
done
echo "$cwd" > "$ctl/cwd"
for kv in "${envs[@]}"; do printf 'export %s=%q\n' "${kv%%=*}" "${kv#*=}"; done > "$ctl/cmd.sh"
printf '%q ' "$@" >> "$ctl/cmd.sh"
echo >> "$ctl/cmd.sh"

# shellcheck disable=SC2054  # the commas are QEMU's
case "${SLIPSENSE_VM_ACCEL:-tcg}" in
  tcg) accel=(-accel tcg,thread=multi -cpu "${SLIPSENSE_VM_CPU:-max,la57=off}") ;;
  kvm) accel=(-accel kvm -cpu host) ;;
  *) die "SLIPSENSE_VM_ACCEL must be tcg or kvm, got '$SLIPSENSE_VM_ACCEL'" ;;
esac
if [ $console -eq 1 ]; then
  chardev=(-chardev "stdio,id=con,signal=off,logfile=$ctl/console.log")
else
  chardev=(-chardev "file,id=con,path=$ctl/console.log")
fi
kernel=$vmdir/vmlinuz
[ -f "$vmdir/vmlinux" ] && kernel=$vmdir/vmlinux   # PVH boot, see build.sh
# panic=-1 with -no-reboot: a kernel panic ends QEMU at once instead of waiting for the timeout.
append="console=ttyS0 quiet loglevel=3 panic=-1 rdinit=/init"
fsargs+=(-fsdev "local,id=fsctl,path=$ctl,security_model=none"
         -device "virtio-9p-pci,fsdev=fsctl,mount_tag=ctl")

start=$EPOCHREALTIME
set +e
timeout -k 5 "$timeout_s" qemu-system-x86_64 -M pc "${accel[@]}" -m "$mem" -smp "$smp" \
  -nodefaults -no-user-config -display none -no-reboot \
  "${chardev[@]}" -serial chardev:con \
  -kernel "$kernel" -initrd "$vmdir/initramfs.img" -append "$append" \
  "${fsargs[@]}" </dev/null >&2 &
qemu_pid=$!
wait $qemu_pid
qrc=$?
qemu_pid=
set -e
elapsed=$(awk -v a="$start" -v b="$EPOCHREALTIME" 'BEGIN { printf "%.2f", b - a }')

[ -f "$ctl/stdout" ] && cat "$ctl/stdout"
[ -f "$ctl/stderr" ] && cat "$ctl/stderr" >&2
show_console() {
  echo "run.sh: $1; the VM's console (last 40 lines):" >&2
  tail -n 40 "$ctl/console.log" >&2 2>/dev/null || true
}
if [ -f "$ctl/rc" ]; then
  rc=$(cat "$ctl/rc")
  [ -n "${SLIPSENSE_VM_TIMES:-}" ] && echo "run.sh: VM boot to power-off ${elapsed}s" >&2
  exit "$rc"
fi
if [ $qrc -eq 124 ] || [ $qrc -eq 137 ]; then
  show_console "timed out after ${timeout_s}s (the command's output so far is above)"
  exit 124
fi
if [ -f "$ctl/error" ]; then
  show_console "the VM could not run the command: $(cat "$ctl/error")"
else
  show_console "QEMU exited with status $qrc before the command finished"
fi
exit 125
