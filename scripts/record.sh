#!/usr/bin/env bash
# Record the fleet's topics into a rosbag2 directory (mcap by default) that `ros2 bag` and bag_play read.
#
#   scripts/record.sh OUTPUT [--domain N] [--params PARAMS] [--topics "a b c"] [--storage mcap|sqlite3]
#                            [--max-bag-size MB] [--max-bag-duration S]
#
# PARAMS (a fleet params file) gives the default topics and the fleet config stored in the bag; without
# it, --topics is required. --max-bag-size / --max-bag-duration split a long run's bag as `ros2 bag record`
# does (OUTPUT/OUTPUT_0.mcap, OUTPUT_1.mcap, ...; each part plays alone). Runs until Ctrl-C (or SIGTERM), then
# stops the recorder, which closes the bag.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/.." && pwd)"

usage() { sed -n '2,10p' "$0" | sed 's/^# \{0,1\}//'; exit 2; }
[ $# -ge 1 ] || usage
case "$1" in -h|--help) usage ;; esac
output="$1"; shift
domain="${ROS_DOMAIN_ID:-0}"
params=""
topics=""
storage=mcap
max_size=""
max_duration=""
while [ $# -gt 0 ]; do
  case "$1" in
    --domain) domain="$2"; shift 2 ;;
    --params) params="$2"; shift 2 ;;
    --topics) topics="$2"; shift 2 ;;
    --storage) storage="$2"; shift 2 ;;
    --max-bag-size) max_size="$2"; shift 2 ;;
    --max-bag-duration) max_duration="$2"; shift 2 ;;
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
decimal() { case "$1" in *.*) printf '%s' "$1" ;; *) printf '%s.0' "$1" ;; esac; }  # a ROS double needs a point
[ -z "$max_size" ] || args+=(-p "max_bag_size_mb:=$(decimal "$max_size")")
[ -z "$max_duration" ] || args+=(-p "max_bag_duration_s:=$(decimal "$max_duration")")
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
