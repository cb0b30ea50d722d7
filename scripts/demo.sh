#!/usr/bin/env bash
# The main job as far as it exists today: the whole fleet graph (kinematic LIMO simulator, mocap stand-in,
# grid-state step clock, cmd_vel dispatcher, CBS expert planner) drives 4 robots across the paper's 5x4
# robot room in real time. Prints the episode metrics, the executed collisions (must be 0) and where the
# logs and the picture of the robots' mocap tracks went; the last line is the metrics as one JSON object.
# Run through `make demo` (or after `source scripts/env.sh`).
set -euo pipefail
cd "$(dirname "$0")/.."
log_dir="out/demo/room-5x4"
rm -rf "$log_dir"
result="$(scripts/bringup.sh params/room-5x4_agents-4.yaml --planner expert --domain "${ROS_DOMAIN_ID:-17}" \
  --log-dir "$log_dir" --timeout 300)"
python - "$result" <<'PY'
import json, sys
m = json.loads(sys.argv[1])
if not m.get("finished"):
    sys.exit(f"demo: the episode did not finish: {m}")
print(f"episode {m['episode']}: success rate {m['success_rate']:.2%}, average step {m['average_step']:.4f}, "
      f"CSR {m['csr']}, sum of costs {m['soc']}, steps {m['steps']} of T_max {m['t_max']}")
print(f"executed collisions: {m['executed_collisions']}")
PY
echo "logs: $log_dir/*.log   mocap tracks: $log_dir/tracks.png"
echo "$result"
