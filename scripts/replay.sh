#!/usr/bin/env bash
# Play a rosbag2 directory back onto the fleet's topics with the recorded timing.
#
#   scripts/replay.sh BAG [--domain N] [--rate R] [--topics "a b c"] [--clock] [--loop] [--wait-for N]
#
# BAG is a bag directory (a split one plays as one bag) or one storage file of a split bag (BAG/BAG_1.mcap),
# which plays on its own.
# --clock publishes /clock from the recorded timestamps (run the other nodes with use_sim_time:=true).
# --wait-for N: start playing once every played topic has N subscriptions (nothing is lost to discovery).
# Ends after the last message (unless --loop); Ctrl-C stops the player.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/.." && pwd)"

usage() { sed -n '2,10p' "$0" | sed 's/^# \{0,1\}//'; exit 2; }
[ $# -ge 1 ] || usage
case "$1" in -h|--help) usage ;; esac
bag="$1"; shift
domain="${ROS_DOMAIN_ID:-0}"
rate=1.0
topics=""
clock=false
loop=false
wait_for=0
while [ $# -gt 0 ]; do
  case "$1" in
    --domain) domain="$2"; shift 2 ;;
    --rate) rate="$2"; shift 2 ;;
    --topics) topics="$2"; shift 2 ;;
    --clock) clock=true; shift ;;
    --loop) loop=true; shift ;;
    --wait-for) wait_for="$2"; shift 2 ;;
    -h|--help) usage ;;
    *) echo "replay.sh: unknown option $1" >&2; usage ;;
  esac
done
[ -e "$bag" ] || { echo "replay.sh: bag '$bag' not found" >&2; exit 2; }
case "$rate" in *.*) ;; *) rate="$rate.0" ;; esac  # a ROS double parameter needs a decimal point
if [ -z "${AMENT_PREFIX_PATH:-}" ] || ! command -v ros2 >/dev/null; then
  # shellcheck disable=SC1091
  source "$root/scripts/env.sh"
fi
export ROS_DOMAIN_ID="$domain"
bag="$(cd "$(dirname "$bag")" && pwd)/$(basename "$bag")"

args=(-p "bag:=$bag" -p "rate:=$rate" -p "publish_clock:=$clock" -p "loop:=$loop" -p "wait_for_subscribers:=$wait_for")
if [ -n "$topics" ]; then
  list="$(echo "$topics" | xargs | sed 's/ /, /g')"
  args+=(-p "topics:=[$list]")
fi

pid=""
cleanup() {
  trap - INT TERM EXIT
  if [ -n "$pid" ]; then
    kill -TERM "$pid" 2>/dev/null || true
    wait "$pid" 2>/dev/null || true
  fi
}
trap cleanup EXIT
trap 'exit 130' INT TERM
ros2 run llm_nar_ros bag_play --ros-args "${args[@]}" &
pid=$!
set +e
wait "$pid"
status=$?
pid=""
exit $status
