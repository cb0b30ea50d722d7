#!/usr/bin/env bash
# Record the fleet's topics into a rosbag2 directory (mcap by default) that `ros2 bag` and bag_play read.
#
#   scripts/record.sh OUTPUT [--domain N] [--params PARAMS] [--topics "a b c"] [--storage mcap|sqlite3]
#
# PARAMS (a fleet params file) gives the default topics and the fleet config stored in the bag; without
# it, --topics is required. Runs until Ctrl-C (or SIGTERM), then stops the recorder, which closes the bag.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/.." && pwd)"

usage() { sed -n '2,7p' "$0" | sed 's/^# \{0,1\}//'; exit 2; }
[ $# -ge 1 ] || usage
case "$1" in -h|--help) usage ;; esac
output="$1"; shift
domain="${ROS_DOMAIN_ID:-0}"
params=""
topics=""
storage=mcap
while [ $# -gt 0 ]; do
  case "$1" in
    --domain) domain="$2"; shift 2 ;;
    --params) params="$2"; shift 2 ;;
    --topics) topics="$2"; shift 2 ;;
    --storage) storage="$2"; shift 2 ;;
    -h|--help) usage ;;
    *) echo "record.sh: unknown option $1" >&2; usage ;;
  esac
done
[ -e "$output" ] && { echo "record.sh: '$output' exists already (a bag is never overwritten)" >&2; exit 2; }
[ -z "$params" ] || [ -f "$params" ] || { echo "record.sh: params file '$params' not found" >&2; exit 2; }
[ -n "$params" ] || [ -n "$topics" ] || { echo "record.sh: give --params or --topics" >&2; exit 2; }
if [ -z "${AMENT_PREFIX_PATH:-}" ] || ! command -v ros2 >/dev/null; then
  # shellcheck disable=SC1091
  source "$root/scripts/env.sh"
fi
export ROS_DOMAIN_ID="$domain"
output="$(mkdir -p "$(dirname "$output")" && cd "$(dirname "$output")" && pwd)/$(basename "$output")"

args=(-p "output:=$output" -p "storage:=$storage")
[ -n "$params" ] && args=(--params-file "$params" "${args[@]}")
if [ -n "$topics" ]; then
  list="$(echo "$topics" | xargs | sed 's/ /, /g')"
  args+=(-p "topics:=[$list]")
fi

pid=""
cleanup() {
  trap - INT TERM EXIT
  # SIGTERM, not SIGINT: background jobs of a non-interactive shell start with SIGINT ignored.
  if [ -n "$pid" ]; then
    kill -TERM "$pid" 2>/dev/null || true
    wait "$pid" 2>/dev/null || true
  fi
}
trap cleanup EXIT
trap 'exit 130' INT TERM
ros2 run llm_nar_ros bag_record --ros-args "${args[@]}" &
pid=$!
echo "record.sh: recording to $output (domain $ROS_DOMAIN_ID); Ctrl-C stops" >&2
set +e
wait "$pid"
status=$?
pid=""
exit $status
