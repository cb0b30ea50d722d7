#!/usr/bin/env bash
# Stop a bring-up left running: the PIDs recorded in its log directory (default: every out/bringup/*/pids).
#   scripts/teardown.sh [LOG_DIR ...]
set -uo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
dirs=("$@")
[ ${#dirs[@]} -gt 0 ] || dirs=("$root"/out/bringup/*/)
for d in "${dirs[@]}"; do
  f="${d%/}/pids"
  [ -f "$f" ] || continue
  while read -r pid name; do
    if kill -0 "$pid" 2>/dev/null; then
      kill -TERM "$pid" 2>/dev/null && echo "stopped $name ($pid)"
    fi
  done < "$f"
  sleep 1
  while read -r pid name; do kill -KILL "$pid" 2>/dev/null || true; done < "$f"
  rm -f "$f"
done
