#!/usr/bin/env bash
# Runs inside the micro-VM (tests/vm/test_vm_vcan.py boots it): records what the host-side test checks,
# one file per check in OUT ($1), so that one check failing does not hide the others.
#   link.txt     vcan0's sysfs type, flags and MTU
#   candump.txt  what candump printed for the frame cansend sent
#   python.json  tests/vm/guest_socketcan.py's report (the python-can round trip)
#   checkout.txt whether the checkout could be written to (it must not)
set -u
out=$1
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)

sys=/sys/class/net/vcan0
echo "type=$(cat $sys/type) flags=$(cat $sys/flags) mtu=$(cat $sys/mtu)" > "$out/link.txt"

# candump exits after one frame (-n 1); keep sending until it has one, so there is no race with its
# socket being bound (-T: candump gives up after 10 s).
candump -n 1 -T 10000 vcan0 > "$out/candump.txt" 2> "$out/candump.err" &
dump=$!
for _ in $(seq 100); do
  kill -0 "$dump" 2>/dev/null || break
  cansend vcan0 123#DEADBEEF
  sleep 0.1
done
wait "$dump"
echo "rc=$?" >> "$out/candump.err"

"$repo/.venv/bin/python" "$here/guest_socketcan.py" > "$out/python.json" 2> "$out/python.err"
echo "rc=$?" >> "$out/python.err"

# The checkout is shared read-only: writing into it must fail.
if touch "$repo/.vm-ro-probe" 2>/dev/null; then echo writable; else echo read-only; fi > "$out/checkout.txt"
