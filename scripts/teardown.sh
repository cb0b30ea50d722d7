#!/usr/bin/env bash
# Stop a bring-up left running: the process groups recorded in its log directory (default: every
# out/bringup/*/pids). Each node of a bring-up runs in its own process group (its pid is the group id), so
# whatever `ros2` started it, the whole group is stopped: SIGINT first (zero twists, bags closed), then SIGTERM,
# then SIGKILL. (A bring-up killed without its cleanup needs none of this: its nodes stop by themselves within
# a heartbeat; this is for nodes started with an older bring-up or with LLM_NAR_SUPERVISOR_PID unset.)
#   scripts/teardown.sh [LOG_DIR ...]
set -uo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
dirs=("$@")
[ ${#dirs[@]} -gt 0 ] || dirs=("$root"/out/bringup/*/)
group_alive() {
  local p
  for p in $(pgrep -g "$1" 2>/dev/null); do
    [ -r "/proc/$p/status" ] && ! grep -q '^State:[[:space:]]*Z' "/proc/$p/status" 2>/dev/null && return 0
  done
  return 1
}
for d in "${dirs[@]}"; do
  f="${d%/}/pids"
  [ -f "$f" ] || continue
  while read -r pid name; do
    group_alive "$pid" || continue
    kill -INT -- "-$pid" 2>/dev/null && echo "stopped $name ($pid)"
  done < "$f"
  for sig in TERM KILL; do
    for _ in $(seq 50); do
      alive=0
      while read -r pid name; do group_alive "$pid" && alive=1; done < "$f"
      [ $alive -eq 0 ] && break
      sleep 0.1
    done
    [ $alive -eq 0 ] && break
    while read -r pid name; do kill "-$sig" -- "-$pid" 2>/dev/null || true; done < "$f"
  done
  rm -f "$f"
done
