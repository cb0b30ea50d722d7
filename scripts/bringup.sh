#!/usr/bin/env bash
# Launch-free bring-up of the fleet graph: every node in its own process, one log file each.
#
#   scripts/bringup.sh PARAMS [--planner expert|lacam|lacam_nar|nar|llm_nar] [--fusion-mode llm_nar|nar|llm]
#                             [--fusion-checkpoint FILE] [--fusion-timing realtime|sync] [--domain N]
#                             [--speedup X] [--timeout S] [--log-dir DIR]
#                             [--record BAG [--max-bag-size MB] [--max-bag-duration S]] [--namespace NS]
#                             [--fleet-id ID] [--no-view] [--no-picture] [--execution lockstep|tpg] [--delays P,LO,HI]
#   scripts/bringup.sh PARAMS --lifelong [--planner pibt|pibt_lns|nar|llm_nar|lacam|lacam_nar|cbs]
#                             [--tasks PROBLEM.json] [--no-generator] [--steps N | --duration S] [--seed N] [...]
#
# --lifelong runs the fleet as a service (README "Lifelong fleet"): every node gets `mode: lifelong`, task_manager
# hands out tasks (from --tasks, a LoRR problem file; else from the seeded generator, unless --no-generator; and
# always from the mapf/tasks topic and RViz2's goal_pose), lifelong_planner plans with --planner (default pibt), and
# the run ends after --steps steps, --duration graph seconds, or on Ctrl-C (SIGINT): grid_state then sends the
# final metrics and the bring-up exits 0 (a clean run). Robots go offline and come back without stopping the rest
# (mapf/fleet, a stale pose, a stuck move). --timeout bounds only the wait for the run's start.
#
# --planner expert (default) plans with CBS (LaCAM* where CBS finds no plan in its budget); --planner lacam and
# lacam_nar run the same expert node planning with LaCAM* (lacam_nar: the GNN-NAR orders its moves) from the
# first plan on, once per episode, replanning on drift; --planner nar runs gnn_nar with drive:=true (the GNN-NAR alone,
# default checkpoint: the shipped weights); --planner llm_nar runs the paper's system: llm_prompter (the LLM,
# embedded SmolLM2 by default), gnn_nar (drive:=false) and fusion, which drives the fleet (--fusion-mode: the
# fusion's mode, default the params file's; --fusion-checkpoint: its weights, default the params file's or the
# shipped fusion.pt; --fusion-timing: realtime, the params file's default, acts once X_L is there with the newest
# LLM answer, sync waits for this step's answer as the paper's tables do). --record BAG also runs bag_record
# for the whole episode; --max-bag-size MB and --max-bag-duration S (graph seconds) split it as
# `ros2 bag record` does (BAG/BAG_0.mcap, BAG_1.mcap, ..., one metadata.yaml; each part replays alone).
# --namespace NS runs every node as /NS/<node> (`-r __ns:=/NS`): all topics are relative, /clock and /tf are
# remapped to /NS/clock and /NS/tf, so two fleets in two namespaces run side by side on one ROS domain. The
# params file's node sections must then be written `/**/<node>:` (a plain `<node>:` applies only to /<node>:
# the node says so and stops). --fleet-id ID replaces the file's fleet_id.
# fleet_view publishes the fleet for RViz2 and Foxglove (mapf/markers, /tf; README "Views"); it only
# watches, no node waits for it, and --no-view leaves it out. --no-picture: the monitor draws no DIR/tracks.png
# (matplotlib, seconds of CPU at the end; DIR/tracks.json is written all the same).
# The step clock (grid_state) starts only once every planner node and the dispatcher say they are ready (the
# LLM's model load takes seconds), so no step is planned by a half-started graph.
# --execution lockstep|tpg gives every node the fleet key `execution` (README "Lifelong fleet" and params/README.md;
# lockstep, the paper's protocol, is the default). --delays P,LO,HI holds robots back in the simulator
# (kinematic_sim's delay_rate, delay_min_s, delay_max_s: each robot starts a hold with probability P per simulated
# second, lasting LO..HI s; '0' none), each hold announced on mapf/events (robot_delayed / robot_released).
# Waits for the episode's finish event, prints the metrics (the last line of output is one JSON object with
# finished, ok, reason, success_rate, average_step, csr, steps, executed_collisions, events, ...), and stops
# exactly the processes it started, also on Ctrl-C: each node runs in its own process group, stopped by group
# (SIGINT, then SIGTERM, then SIGKILL), so nothing survives whichever `ros2` started it; their PIDs (= process
# group ids) are recorded in DIR/pids for scripts/teardown.sh. If this script itself is killed (SIGKILL), every
# node notices within a heartbeat and stops by itself (the dispatcher sends zero twists first).
# The fleet id is --fleet-id, the params file's `fleet_id` or made here ([<ns>-]<map>-<pid>-<random>); every node
# gets it. The overrides of each node (speedup, use_sim_time, watch_nodes, ...) go into DIR/params/<node>.yaml,
# one section named by the node's full name, given after the params file: it wins over the file's sections in
# any namespace (a node-targeted `-p node:param:=v` would not apply to /NS/node).
# Refuses to start (exit 2) when nodes of the same names already run on the ROS domain (another graph).
#
# Exit status: 0 an episode finished with no executed collision and no failure; 1 the episode ended in a
# failure (robot_timeout, collision, geofence, lost node, action timeout, the monitor's timeout after start) or
# the monitor itself failed; 2 usage or configuration (bad params file or option, a node that stops at start-up,
# the monitor included, another graph on the domain); 3 no episode started within --timeout; 130 interrupted
# (Ctrl-C, SIGTERM). The python3 on PATH (ROS 2 Jazzy's, or the venv's through scripts/env.sh) checks the file.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/.." && pwd)"

usage() { awk 'NR > 1 && !/^#/ { exit } NR > 1' "$0" | sed 's/^# \{0,1\}//'; exit 2; }  # the header comment
[ $# -ge 1 ] || usage
params="$1"; shift
planner=expert
fusion_mode=""
fusion_timing=""
fusion_checkpoint=""
domain="${ROS_DOMAIN_ID:-0}"
speedup=""
timeout_s=300
log_dir=""
record=""
namespace=""
fleet_id=""
view=true
picture=true
lifelong=false
tasks_file=""
generator=true
steps=0
duration=0
seed=0
max_bag_size=0
max_bag_duration=0
execution=""
delays=""
while [ $# -gt 0 ]; do
  case "$1" in
    --planner) planner="$2"; shift 2 ;;
    --fusion-mode) fusion_mode="$2"; shift 2 ;;
    --fusion-timing) fusion_timing="$2"; shift 2 ;;
    --fusion-checkpoint) fusion_checkpoint="$2"; shift 2 ;;
    --domain) domain="$2"; shift 2 ;;
    --speedup) speedup="$2"; shift 2 ;;
    --timeout) timeout_s="$2"; shift 2 ;;
    --log-dir) log_dir="$2"; shift 2 ;;
    --record) record="$2"; shift 2 ;;
    --namespace) namespace="$2"; shift 2 ;;
    --fleet-id) fleet_id="$2"; shift 2 ;;
    --no-view) view=false; shift ;;
    --no-picture) picture=false; shift ;;
    --lifelong) lifelong=true; shift ;;
    --tasks) tasks_file="$2"; shift 2 ;;
    --no-generator) generator=false; shift ;;
    --steps) steps="$2"; shift 2 ;;
    --duration) duration="$2"; shift 2 ;;
    --seed) seed="$2"; shift 2 ;;
    --max-bag-size) max_bag_size="$2"; shift 2 ;;
    --max-bag-duration) max_bag_duration="$2"; shift 2 ;;
    --execution) execution="$2"; shift 2 ;;
    --delays) delays="$2"; shift 2 ;;
    -h|--help) usage ;;
    *) echo "bringup.sh: unknown option $1" >&2; usage ;;
  esac
done
[ -f "$params" ] || { echo "bringup.sh: params file '$params' not found" >&2; exit 2; }
namespace="${namespace#/}"; namespace="${namespace%/}"
if [ -n "$namespace" ] && ! printf '%s' "$namespace" | grep -Eq '^[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$'; then
  echo "bringup.sh: --namespace '$namespace' is not a ROS namespace (names of letters, digits and '_', not" \
       "starting with a digit, joined by '/')" >&2; exit 2
fi
ns="${namespace:+/$namespace}"   # '' or /fleetA: every node's full name is $ns/<node>
ns_args=()
# /clock and /tf are absolute in ROS (rclpy's time source reads /clock; TF is /tf): remapped, or two simulators'
# clocks and two fleets' frames would mix (as multi-robot ROS setups remap /tf into the robot's namespace).
[ -z "$ns" ] || ns_args=(-r "__ns:=$ns" -r "/clock:=$ns/clock" -r "/tf:=$ns/tf")
# A sourced ROS 2 environment (a Jazzy install and this package's install/setup.bash), else scripts/env.sh's.
if [ -z "${AMENT_PREFIX_PATH:-}" ] || ! command -v ros2 >/dev/null; then
  # shellcheck disable=SC1091
  source "$root/scripts/env.sh" || exit 2
fi
# The python3 on PATH does the checks below: ROS 2 Jazzy's (with the package's requirements), or the venv's
# that scripts/env.sh puts there. It must import this checkout's llm_nar_ros (PYTHONPATH) and its YAML reader.
command -v python3 >/dev/null || { echo "bringup.sh: no python3 on PATH (source scripts/env.sh, or install ROS 2 Jazzy's)" >&2; exit 2; }
if ! why="$(PYTHONPATH="$root${PYTHONPATH:+:$PYTHONPATH}" python3 -c 'import llm_nar_ros.core.params_check' 2>&1)"; then
  echo "bringup.sh: python3 on PATH ($(command -v python3)) cannot import llm_nar_ros: $(printf '%s' "$why" | tail -n 1)" \
       "(source scripts/env.sh, or install the package and its requirements)" >&2
  exit 2
fi
# YAML syntax and parameter types checked before any node starts (prints one `error: FILE:LINE: ...` line).
PYTHONPATH="$root${PYTHONPATH:+:$PYTHONPATH}" python3 -m llm_nar_ros.core.params_check "$params" || exit 2
if [ "$lifelong" = false ] && [ -n "$tasks_file" ] || [ "$lifelong" = false ] && [ "$steps$duration" != 00 ]; then
  echo "bringup.sh: --tasks, --steps and --duration go with --lifelong" >&2; exit 2
fi
for v in "$steps" "$seed"; do
  printf '%s' "$v" | grep -Eq '^[0-9]+$' || { echo "bringup.sh: --steps and --seed take a whole number, got '$v'" >&2; exit 2; }
done
for v in "$max_bag_size" "$max_bag_duration"; do
  printf '%s' "$v" | grep -Eq '^[0-9]+([.][0-9]+)?$' || { echo "bringup.sh: --max-bag-size and --max-bag-duration take a number, got '$v'" >&2; exit 2; }
done
if [ -z "$record" ] && [ "$max_bag_size$max_bag_duration" != 00 ]; then
  echo "bringup.sh: --max-bag-size and --max-bag-duration go with --record" >&2; exit 2
fi
printf '%s' "$duration" | grep -Eq '^[0-9]+([.][0-9]+)?$' || { echo "bringup.sh: --duration takes seconds, got '$duration'" >&2; exit 2; }
if [ "$steps" != 0 ] && [ "$duration" != 0 ]; then
  echo "bringup.sh: give --steps or --duration, not both" >&2; exit 2
fi
if [ -n "$tasks_file" ]; then
  [ -f "$tasks_file" ] || { echo "bringup.sh: tasks file '$tasks_file' not found" >&2; exit 2; }
  tasks_file="$(cd "$(dirname "$tasks_file")" && pwd)/$(basename "$tasks_file")"
  generator=false
fi
[ "$lifelong" = false ] || [ "$planner" != expert ] || planner=pibt
# planner_nodes: the executables (and node names) of the planner; the last one drives the fleet.
if [ "$lifelong" = true ]; then
  case "$planner" in
    pibt|pibt_lns|nar|llm_nar|lacam|lacam_nar|cbs) planner_nodes=(lifelong_planner) ;;
    *) echo "bringup.sh: unknown lifelong planner '$planner' (known: pibt, pibt_lns, nar, llm_nar, lacam, lacam_nar, cbs)" >&2; exit 2 ;;
  esac
else
case "$planner" in
  expert|lacam|lacam_nar) planner_nodes=(expert) ;;
  nar) planner_nodes=(gnn_nar) ;;
  llm_nar) planner_nodes=(llm_prompter gnn_nar fusion) ;;
  *) echo "bringup.sh: unknown planner '$planner' (known: expert, lacam, lacam_nar, nar, llm_nar)" >&2; exit 2 ;;
esac
fi
if [ "$planner" != llm_nar ] && [ -n "$fusion_mode$fusion_checkpoint$fusion_timing" ]; then
  echo "bringup.sh: --fusion-mode, --fusion-checkpoint and --fusion-timing go with --planner llm_nar" >&2; exit 2
fi
if [ -n "$fleet_id" ] && ! printf '%s' "$fleet_id" | grep -Eq '^[A-Za-z0-9_.-]{1,64}$'; then
  echo "bringup.sh: --fleet-id '$fleet_id': 1 to 64 letters, digits, '_', '.' or '-'" >&2; exit 2
fi
case "${execution:-lockstep}" in
  lockstep|tpg) ;;
  *) echo "bringup.sh: unknown execution '$execution' (known: lockstep, tpg)" >&2; exit 2 ;;
esac
if [ "$execution" = tpg ] && [ "$planner" = llm_nar ]; then
  # An LLM round takes seconds: it cannot roll a window out (README, "Execution without lockstep").
  echo "bringup.sh: --execution tpg does not go with --planner llm_nar (it runs lockstep); pick expert, lacam, lacam_nar, nar or (lifelong) pibt" >&2; exit 2
fi
delay_args=()   # kinematic_sim's delay parameters, KEY VALUE (YAML doubles), from --delays
if [ -n "$delays" ]; then
  # core/delays.py parses it (the one parser of P,LO,HI), naming the part at fault
  if ! spec="$(PYTHONPATH="$root${PYTHONPATH:+:$PYTHONPATH}" python3 -c 'import sys
from llm_nar_ros.core.delays import DelaySpec
from llm_nar_ros.core.errors import ConfigError
try:
    spec = DelaySpec.parse(sys.argv[1])
except ConfigError as exc:
    sys.exit(str(exc))
double = lambda v: f"{v:.12f}".rstrip("0") + "0"  # a decimal point, no exponent: a ROS double from YAML
print(*(double(v) for v in ((spec.rate,) if spec.none else (spec.rate, spec.lo, spec.hi))))' "$delays" 2>&1)"; then
    echo "bringup.sh: --delays '$delays': $spec" >&2; exit 2
  fi
  read -r d_rate d_lo d_hi <<< "$spec"
  delay_args=(delay_rate "$d_rate")
  [ -z "${d_lo:-}" ] || delay_args+=(delay_min_s "$d_lo" delay_max_s "$d_hi")
fi
case "${fusion_timing:-realtime}" in
  realtime|sync) ;;
  *) echo "bringup.sh: unknown fusion timing '$fusion_timing' (known: realtime, sync)" >&2; exit 2 ;;
esac
case "${fusion_mode:-llm_nar}" in
  llm_nar|nar|llm) ;;
  *) echo "bringup.sh: unknown fusion mode '$fusion_mode' (known: llm_nar, nar, llm)" >&2; exit 2 ;;
esac
if [ -n "$fusion_checkpoint" ]; then
  [ -f "$fusion_checkpoint" ] || { echo "bringup.sh: fusion checkpoint '$fusion_checkpoint' not found" >&2; exit 2; }
  fusion_checkpoint="$(cd "$(dirname "$fusion_checkpoint")" && pwd)/$(basename "$fusion_checkpoint")"
fi
yaml_str() { local q="'"; printf "'%s'" "${1//$q/$q$q}"; }  # a YAML single-quoted string
node_args() {  # node_args NAME: the planner-specific overrides of one planner node, KEY VALUE (YAML) a line each
  case "$planner:$1" in
    *:lifelong_planner) printf '%s\n' planner "$planner" seed "$seed" ;;
    lacam:expert|lacam_nar:expert) printf '%s\n' planner "$planner" ;;
    nar:gnn_nar) printf '%s\n' drive true ;;
    llm_nar:gnn_nar) printf '%s\n' drive false ;;
    llm_nar:fusion)
      [ -z "$fusion_mode" ] || printf '%s\n' mode "$fusion_mode"
      [ -z "$fusion_timing" ] || printf '%s\n' timing "$fusion_timing"
      [ -z "$fusion_checkpoint" ] || printf '%s\n' checkpoint "$(yaml_str "$fusion_checkpoint")" ;;
  esac
}
params="$(cd "$(dirname "$params")" && pwd)/$(basename "$params")"
[ -n "$fleet_id" ] || fleet_id="$(python3 -c 'import sys, yaml
print((((yaml.safe_load(open(sys.argv[1])) or {}).get("/**") or {}).get("ros__parameters") or {}).get("fleet_id") or "")' \
  "$params")"
[ -n "$fleet_id" ] || fleet_id="$(printf '%s' "${namespace:+$namespace-}$(basename "$params" .yaml)" | tr -c 'A-Za-z0-9_.-' '_')-$$-$RANDOM"
export ROS_DOMAIN_ID="$domain"
log_dir="${log_dir:-$root/out/bringup/$(basename "$params" .yaml)-$(date +%Y%m%d-%H%M%S)}"
mkdir -p "$log_dir/params"
export ROS_LOG_DIR="$log_dir/ros"
: > "$log_dir/pids"

pids=()
group_alive() {  # group_alive PGID: some process of the group is running (not a zombie)
  local p
  for p in $(pgrep -g "$1" 2>/dev/null); do
    [ -r "/proc/$p/status" ] && ! grep -q '^State:[[:space:]]*Z' "/proc/$p/status" 2>/dev/null && return 0
  done
  return 1
}
stop_groups() {  # stop_groups SIGNAL TENTHS: signal every group, wait up to TENTHS/10 s for all to end
  local pid alive
  for pid in "${pids[@]}"; do kill "-$1" -- "-$pid" 2>/dev/null || true; done
  for _ in $(seq "$2"); do
    alive=0
    for pid in "${pids[@]}"; do group_alive "$pid" && alive=1 && break; done
    [ $alive -eq 0 ] && return 0
    sleep 0.1
  done
  return 1
}
pid_of() {  # pid_of NAME: the newest process of that node (scripts/restart_node.sh adds restarted ones to DIR/pids)
  awk -v n="$1" '$2 == n { p = $1 } END { if (p) print p }' "$log_dir/pids" 2>/dev/null
}
cleanup() {
  trap - INT TERM EXIT
  # Nodes restarted by scripts/restart_node.sh during the run are in DIR/pids too: stopped like the others.
  local p
  for p in $(awk '{ print $1 }' "$log_dir/pids" 2>/dev/null); do
    case " ${pids[*]-} " in *" $p "*) ;; *) pids+=("$p") ;; esac
  done
  # By process group: SIGINT first (every node stops cleanly on it: the dispatcher sends zero twists, the
  # recorder closes its bag), SIGTERM for what still runs, SIGKILL last.
  stop_groups INT 100 || stop_groups TERM 50 || stop_groups KILL 20 || true
  wait 2>/dev/null || true
  rm -f "$log_dir/pids"
}
trap cleanup EXIT
if [ "$lifelong" = true ]; then
  # Ctrl-C ends a lifelong run cleanly: grid_state (SIGINT) sends the final metrics, the monitor prints them.
  stop_asked=false
  trap 'stop_asked=true' INT
  trap 'exit 130' TERM
else
  trap 'exit 130' INT TERM
fi
export LLM_NAR_SUPERVISOR_PID=$$  # every node stops by itself when this script is gone (nodes/common.py)
mkdir -p "$log_dir/cmd"
printf 'export ROS_DOMAIN_ID=%q LLM_NAR_SUPERVISOR_PID=%q\n' "$ROS_DOMAIN_ID" "$$" > "$log_dir/cmd/env"

sim_time=false
if [ -n "$speedup" ]; then
  case "$speedup" in *.*) ;; *) speedup="$speedup.0" ;; esac  # a ROS double parameter needs a decimal point
  awk "BEGIN{exit !($speedup != 1.0)}" && sim_time=true
fi

overrides() {  # overrides NAME [KEY VALUE]...: write DIR/params/NAME.yaml, the node's own overrides (YAML values)
  local name="$1"; shift
  # A section named by the node's full name, in a file given after the params file: rcl applies the matching
  # sections in the order it first met their names, so this one comes last and wins (a global -p would lose
  # to the file's node sections, and a node-targeted -p does not reach /NS/node).
  {
    printf '%s:\n  ros__parameters:\n' "$ns/$name"
    if [ "$name" = kinematic_sim ]; then
      printf '    use_sim_time: false\n'
      [ -z "$speedup" ] || printf '    speedup: %s\n' "$speedup"
    else
      printf '    use_sim_time: %s\n' "$sim_time"
    fi
    [ "$lifelong" = false ] || printf '    mode: lifelong\n'
    [ -z "$execution" ] || printf '    execution: %s\n' "$execution"
    while [ $# -ge 2 ]; do printf '    %s: %s\n' "$1" "$2"; shift 2; done
  } > "$log_dir/params/$name.yaml"
}
start() {  # start NAME [KEY VALUE]...: one process, its own log file, its own overrides
  local name="$1"; shift
  overrides "$name" "$@"
  # setsid: its own session and process group (the pid is the group id), stopped by group in cleanup.
  # How it was started, for scripts/restart_node.sh (an operator restarting one node of a live run).
  mkdir -p "$log_dir/cmd"
  printf '%q ' ros2 run llm_nar_ros "$name" --ros-args --params-file "$params" --params-file "$log_dir/params/$name.yaml" \
    -p "fleet_id:=$(yaml_str "$fleet_id")" ${ns_args[@]+"${ns_args[@]}"} > "$log_dir/cmd/$name"
  setsid ros2 run llm_nar_ros "$name" --ros-args --params-file "$params" --params-file "$log_dir/params/$name.yaml" \
    -p "fleet_id:=$(yaml_str "$fleet_id")" ${ns_args[@]+"${ns_args[@]}"} > "$log_dir/$name.log" 2>&1 < /dev/null &
  pids+=("$!")
  echo "$! $name" >> "$log_dir/pids"
}
logger_of() {  # logger_of NAME: the node's logger name as its log lines show it ([fleetA.dispatcher])
  local n="${ns#/}"
  printf '%s' "${n:+${n//\//.}.}$1"
}

# Another graph of the same node names on this domain would mix its poses, states and commands with ours.
if ! ros2 run llm_nar_ros fleet_probe --ros-args ${ns_args[@]+"${ns_args[@]}"} -p "fleet_id:=$(yaml_str "$fleet_id")" \
    -p "names:=[kinematic_sim,mocap,grid_state,dispatcher,episode_monitor,${planner_nodes[*]// /,}$([ "$lifelong" = false ] || printf ,task_manager)]" \
    > "$log_dir/fleet_probe.log" 2>&1; then
  grep -h "^error:" "$log_dir/fleet_probe.log" >&2 || tail -n 5 "$log_dir/fleet_probe.log" >&2
  exit 2
fi
# The monitor first, so that it hears every event of the episode.
picture_file=""
[ "$picture" = true ] && picture_file="$log_dir/tracks.png"
start episode_monitor timeout_s "${timeout_s%.*}.0" picture "$(yaml_str "$picture_file")" \
  log_dir "$(yaml_str "$log_dir")" planner "$(yaml_str "$planner")"
monitor="${pids[-1]}"
if [ -n "$record" ]; then
  [ -e "$record" ] && { echo "bringup.sh: '$record' exists already (a bag is never overwritten)" >&2; exit 2; }
  start bag_record output "$(yaml_str "$(cd "$(dirname "$record")" && pwd)/$(basename "$record")")" \
    max_bag_size_mb "$(printf '%s' "$max_bag_size" | sed 's/^\([0-9]*\)$/\1.0/')" \
    max_bag_duration_s "$(printf '%s' "$max_bag_duration" | sed 's/^\([0-9]*\)$/\1.0/')"
  # The recorder subscribes before the graph starts (a slow import on a loaded machine must not cost steps).
  for _ in $(seq 300); do
    grep -q "recording [0-9]* topics" "$log_dir/bag_record.log" 2>/dev/null && break
    kill -0 "${pids[-1]}" 2>/dev/null || { echo "bringup.sh: bag_record exited; see $log_dir/bag_record.log" >&2; exit 2; }
    sleep 0.1
  done
fi
running() { [ -r "/proc/$1/status" ] && ! grep -q '^State:[[:space:]]*Z' "/proc/$1/status" 2>/dev/null; }
declare -A node_pid
stopped() {  # stopped NAME: it exited (a bad parameter or checkpoint at start-up): say why and end the bring-up
  echo "bringup.sh: $1 stopped before the episode finished; see $log_dir/$1.log:" >&2
  tail -n 5 "$log_dir/$1.log" >&2
  exit 2
}
watched="[$ns/kinematic_sim,$ns/mocap,$ns/dispatcher,$ns/grid_state$(printf ",$ns/%s" "${planner_nodes[@]}")]"
start kinematic_sim ${delay_args[@]+"${delay_args[@]}"}
start mocap
[ "$view" = false ] || start fleet_view
start dispatcher watch_nodes "$watched"
node_pid[dispatcher]="${pids[-1]}"
for name in "${planner_nodes[@]}"; do
  mapfile -t args < <(node_args "$name")
  start "$name" ${args[@]+"${args[@]}"}
  node_pid[$name]="${pids[-1]}"
done
# Every planner node and the dispatcher ready (model and weights loaded, subscriptions made) before the step
# clock starts; a node that exits meanwhile ends the bring-up at once. A monitor that has ended (--timeout
# passed, or it stopped at start-up) leaves nothing to start: its exit status decides below.
if [ "$lifelong" = true ]; then
  start task_manager journal "$(yaml_str "$log_dir/task_journal.json")" tasks_file "$(yaml_str "$tasks_file")" \
    generator "$generator" seed "$seed"
  node_pid[task_manager]="${pids[-1]}"
fi
ready_nodes=("${planner_nodes[@]}" dispatcher)
[ "$lifelong" = false ] || ready_nodes+=(task_manager)
for name in "${ready_nodes[@]}"; do
  for _ in $(seq $((${timeout_s%.*} * 10))); do
    grep -qF "[$(logger_of "$name")]: $name ready" "$log_dir/$name.log" 2>/dev/null && break
    running "${node_pid[$name]}" || stopped "$name"
    running "$monitor" || break 2
    sleep 0.1
  done
done
if running "$monitor"; then
  if [ "$lifelong" = true ]; then
    start grid_state watch_nodes "$watched" journal "$(yaml_str "$log_dir/journal.json")" steps "$steps" \
      duration_s "$(printf '%s' "$duration" | sed 's/^\([0-9]*\)$/\1.0/')"
  else
    start grid_state watch_nodes "$watched" journal "$(yaml_str "$log_dir/journal.json")"
  fi
  node_pid[grid_state]="${pids[-1]}"
  echo "bring-up: $(basename "$params"), planner $planner (${planner_nodes[*]}), fleet $fleet_id, domain $ROS_DOMAIN_ID${ns:+, namespace $ns}${speedup:+, speedup $speedup}${execution:+, execution $execution}${delays:+, delays $delays}; logs in $log_dir" >&2
fi

# A node that stops before the episode started (a bad input at start-up) ends the bring-up now (exit 2);
# once the episode runs, a lost node is the graph's business: grid_state pauses it and names the node, and
# past its grace the episode fails (exit 1).
stop_sent=""
while running "$monitor"; do
  if [ ! -f "$log_dir/journal.json" ]; then  # grid_state writes it from state 0 on
    for name in "${planner_nodes[@]}" dispatcher grid_state; do
      running "${node_pid[$name]}" || stopped "$name"
    done
  fi
  if [ "$lifelong" = true ] && [ "$stop_asked" = true ]; then
    if [ -z "$stop_sent" ]; then
      echo "bring-up: stopping the lifelong run (SIGINT to grid_state: it sends the final metrics)" >&2
      kill -INT -- "-$(pid_of grid_state)" 2>/dev/null || true
      stop_sent=$SECONDS
    elif [ $((SECONDS - stop_sent)) -gt 30 ]; then
      echo "bring-up: no final metrics 30 s after SIGINT; stopping every node" >&2; break
    fi
  fi
  sleep 0.2 || true
done
set +e
wait "$monitor"
status=$?
set -e
for name in kinematic_sim mocap grid_state dispatcher fleet_view "${planner_nodes[@]}"; do
  grep -h "Traceback\|error:" "$log_dir/$name.log" >/dev/null 2>&1 && echo "warning: $name logged errors (see $log_dir/$name.log)" >&2
done
result="$(tail -n 1 "$log_dir/episode_monitor.log")"
# The monitor's exit status is the bring-up's (README, "Exit status"): 0, 1 (a failure, its reason in the
# metrics), 2 (it stopped at start-up: its parameters, as any node's), 3 (no episode within --timeout).
case "$status:$result" in
  0:*) ;;
  1:{*) echo "bring-up: the episode ended in a failure ($(printf '%s' "$result" | sed -n 's/.*"reason": "\([^"]*\)".*/\1/p')); see $log_dir" >&2 ;;
  2:*) stopped episode_monitor ;;
  3:*) echo "bring-up: no episode started within ${timeout_s} s; see $log_dir" >&2 ;;
  *) echo "bring-up: the episode monitor failed (exit $status); see $log_dir/episode_monitor.log" >&2; status=1 ;;
esac
grep -v '^{' "$log_dir/episode_monitor.log" | grep "event " | sed 's/^\[[^]]*\] \[[^]]*\] \[[^]]*\]: //' >&2 || true
case "$result" in "{"*) echo "$result" ;; esac  # the metrics, unless the monitor died without them
exit $status
