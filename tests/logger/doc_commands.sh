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
# bg commands start first; the fg ones start once each bg one shows output (its stdout, or the
# file it redirects to), or after SETTLE_S; 3 s after the last fg one the bg ones are stopped
# (SIGINT to their process group, SIGKILL if still there 20 s later). Python runs unbuffered, so
# what a bg tool printed is in its file when it is stopped.
set -u
work=$1 settle=$2 fg_limit=$3
export TERM=xterm PYTHONUNBUFFERED=1

ready() {  # $1 id, $2 command, $3 seconds waited: is the bg command up?
  local target=""
  case "$2" in
    *cantools*|*python*) ;;  # slow to start: up once it has printed or written something
    *) [ "$3" -ge 2 ] && return 0 ;;  # a C tool (candump) is up at once
  esac
  case "$2" in *"> "*) target=${2##*> } ;; esac
  [ -s "$1.out" ] || { [ -n "$target" ] && [ -s "$target" ]; }
}
for block in "$work"/block*/; do
  cd "$block" || exit 125
  pids=() ids=() cmds=()
  while IFS=$'\t' read -r id kind cmd; do
    case "$kind" in
      bg) setsid bash -c "$cmd" > "$id.out" 2> "$id.err" < /dev/null & ;;
      tty) setsid script -qfec "$cmd" /dev/null > "$id.out" 2> "$id.err" < /dev/null & ;;
      *) continue ;;
    esac
    pids+=($!) ids+=("$id") cmds+=("$cmd")
  done < commands.tsv
  for ((t = 0; t < settle; t++)); do
    all_up=1
    for i in "${!pids[@]}"; do ready "${ids[$i]}" "${cmds[$i]}" "$t" || all_up=0; done
    [ $all_up -eq 1 ] && break
    sleep 1
  done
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
  for ((t = 0; t < 20; t++)); do
    alive=0
    for pid in "${pids[@]}"; do kill -0 "$pid" 2>/dev/null && alive=1; done
    [ $alive -eq 0 ] && break
    sleep 1
  done
  for i in "${!pids[@]}"; do
    kill -KILL -- "-${pids[$i]}" 2>/dev/null
    wait "${pids[$i]}" 2>/dev/null
    rc=$?
    [ -s "${ids[$i]}.rc" ] || echo "$rc" > "${ids[$i]}.rc"
  done
done
exit 0
