#!/usr/bin/env bash
# The main job as far as it exists today: solve one of the paper's instances (20x20, 10% obstacles,
# 10 agents, the setting of its Fig. 3) with the optimal CBS expert, print the metrics and save a
# picture of the paths. Run through `make demo` (or after `source scripts/env.sh`).
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p out/demo
ros2 run llm_nar_ros llm-nar solve --random 20 --obstacles 0.1 --agents 10 --seed 0 --planner cbs \
  --plot out/demo/cbs_paths.png
echo "picture of the paths: out/demo/cbs_paths.png"
