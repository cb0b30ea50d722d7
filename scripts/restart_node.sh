#!/usr/bin/env bash
# Restart one node of a running bring-up, as scripts/bringup.sh started it (same params, overrides, fleet id):
#
#   scripts/restart_node.sh LOG_DIR NODE
#
# For an operator (a node that crashed, an updated planner) and for the soak test (bench/lifelong_soak.py kills
# task_manager and grid_state and brings them back). The node's journal (grid_state's journal.json,
# task_manager's task_journal.json in LOG_DIR) lets it go on where it was. Its pid is added to LOG_DIR/pids, so
# the bring-up's cleanup and scripts/teardown.sh stop it too. The node's earlier log is kept as NODE.log.<n>.
# Exit status: 0 started (prints the pid), 2 no such bring-up or node.
set -euo pipefail
[ $# -eq 2 ] || { sed -n '2,/^set /p' "$0" | sed '$d; s/^# \{0,1\}//' >&2; exit 2; }
log_dir="$1"; name="$2"
cmd="$log_dir/cmd/$name"
[ -f "$cmd" ] || { echo "restart_node.sh: no start command for '$name' in $log_dir/cmd (not started by bringup.sh?)" >&2; exit 2; }
[ -f "$log_dir/pids" ] || { echo "restart_node.sh: $log_dir/pids is gone: the bring-up has ended" >&2; exit 2; }
here="$(cd "$(dirname "$0")" && pwd)"
if [ -z "${AMENT_PREFIX_PATH:-}" ] || ! command -v ros2 >/dev/null; then
  # shellcheck disable=SC1091
  source "$here/env.sh" || exit 2
fi
n=1
while [ -e "$log_dir/$name.log.$n" ]; do n=$((n + 1)); done
[ ! -e "$log_dir/$name.log" ] || mv "$log_dir/$name.log" "$log_dir/$name.log.$n"
export ROS_LOG_DIR="$log_dir/ros"
# shellcheck disable=SC1091
source "$log_dir/cmd/env"   # the bring-up's domain and supervisor: the node stops with the bring-up
# exec: the background process itself becomes the node, in a session of its own (its pid is its process group,
# stopped by group like every node bring-up started).
(eval "exec setsid $(cat "$cmd")") > "$log_dir/$name.log" 2>&1 < /dev/null &
echo "$! $name" >> "$log_dir/pids"
echo "$!"
