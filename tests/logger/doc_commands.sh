#!/usr/bin/env bash
# Runs commands exactly as the docs print them, one code block at a time, for
# tests/logger/test_doc_commands.py (on this machine, and inside the vcan micro-VM for the ones that
# need kernel CAN).
# Usage: doc_commands.sh WORK SETTLE_S FG_LIMIT_S
#   WORK/blockN/commands.tsv  one command per line: ID<TAB>KIND<TAB>COMMAND, KIND one of
#                             fg  runs to its end (killed after FG_LIMIT_S),
#                             bg  runs until the block's fg commands are done (candump, a monitor),
#                             tty a bg command that needs a terminal (run under script(1));
#   each block's commands run in WORK/blockN; ID.out, ID.err and ID.rc land beside them (rc
#   "stopped" for a bg command still running when it was stopped, its exit status if it ended).
# bg commands start first and get SETTLE_S to come up (2 s when none of them is a Python tool);
# the fg ones run in order; 3 s later the bg ones are stopped (SIGINT to their process group,
# then SIGKILL).
set -u
work=$1 settle=$2 fg_limit=$3
export TERM=xterm
for block in "$work"/block*/; do
  cd "$block" || exit 125
  pids=() ids=() wait_s=2
  while IFS=$'\t' read -r id kind cmd; do
    case "$kind" in
      bg) setsid bash -c "$cmd" > "$id.out" 2> "$id.err" < /dev/null & ;;
      tty) setsid script -qfec "$cmd" /dev/null > "$id.out" 2> "$id.err" < /dev/null & ;;
      *) continue ;;
    esac
    pids+=($!) ids+=("$id")
    case "$cmd" in *cantools*|*python*) wait_s=$settle ;; esac
  done < commands.tsv
  [ ${#pids[@]} -eq 0 ] || sleep "$wait_s"
  while IFS=$'\t' read -r id kind cmd; do
    [ "$kind" = fg ] || continue
    timeout "$fg_limit" bash -c "$cmd" > "$id.out" 2> "$id.err" < /dev/null
    echo $? > "$id.rc"
  done < commands.tsv
  [ ${#pids[@]} -eq 0 ] && continue
  sleep 3
  for i in "${!pids[@]}"; do
    if kill -0 "${pids[$i]}" 2>/dev/null; then
      echo stopped > "${ids[$i]}.rc"
      kill -INT -- "-${pids[$i]}" 2>/dev/null
    fi
  done
  sleep 1
  for i in "${!pids[@]}"; do
    kill -KILL -- "-${pids[$i]}" 2>/dev/null
    wait "${pids[$i]}" 2>/dev/null
    rc=$?
    [ -s "${ids[$i]}.rc" ] || echo "$rc" > "${ids[$i]}.rc"
  done
done
exit 0
