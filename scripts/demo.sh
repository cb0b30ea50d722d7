#!/usr/bin/env bash
# The main job: the paper's whole LLM-NAR system drives 4 robots across its 5x4 robot room in real time, seven
# processes over DDS: kinematic LIMO simulator, mocap stand-in, grid-state step clock, llm_prompter (the
# embedded SmolLM2 answers every step), gnn_nar (X_L of the same step), fusion (Theta and X_L fused, shielded
# acting) and the cmd_vel dispatcher. Prints the episode metrics, the executed collisions (must be 0), what the
# fusion acted on at each step, how many steps fused a fresh, a stale (an older state's) or no LLM answer (the
# fusion's realtime timing: no step waits more than step_budget_s for the LLM), and where the logs and the picture of the robots' mocap tracks went; the last
# line is the metrics as one JSON object.
# Weights: the shipped llm_nar_ros/weights/fusion.pt, or the file FUSION_CHECKPOINT names. DDS domain:
# $ROS_DOMAIN_ID where set, else the "demo" block of llm_nar_ros/domains.py (80 + $LLM_NAR_DOMAIN_BASE).
# Run through `make demo` (or after `source scripts/env.sh`).
set -euo pipefail
cd "$(dirname "$0")/.."
log_dir="out/demo/room-5x4"
rm -rf "$log_dir"
result="$(scripts/bringup.sh params/room-5x4_agents-4.yaml --planner llm_nar \
  ${FUSION_CHECKPOINT:+--fusion-checkpoint "$FUSION_CHECKPOINT"} --domain "${ROS_DOMAIN_ID:-$(python3 -m llm_nar_ros.domains demo)}" \
  --log-dir "$log_dir" --timeout 300)"
python3 - "$result" "$log_dir/fusion.log" <<'PY'
import collections, json, re, sys
m = json.loads(sys.argv[1])
if not m.get("finished"):
    sys.exit(f"demo: the episode did not finish: {m}")
print(f"episode {m['episode']}: success rate {m['success_rate']:.2%}, average step {m['average_step']:.4f}, "
      f"CSR {m['csr']}, sum of costs {m['soc']}, steps {m['steps']} of T_max {m['t_max']}")
print(f"executed collisions: {m['executed_collisions']}")
steps = re.findall(r"step \d+: acted on (\w+) after [\d.]+ ms \(LLM answer (\w+)", open(sys.argv[2]).read())
acted = collections.Counter(src for src, _ in steps)
used = collections.Counter(use for _, use in steps)
print("fusion acted on: " + ", ".join(f"{k} {v} steps" for k, v in sorted(acted.items())))
print("LLM answer used: " + ", ".join(f"{k} {used[k]} steps" for k in ("fresh", "stale", "none")))
PY
echo "logs: $log_dir/*.log   mocap tracks: $log_dir/tracks.png"
echo "$result"
