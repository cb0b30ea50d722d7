#!/usr/bin/env bash
# Re-record the bags of test/data/bags/ from real runs of the graph (expert planner, speedup 4):
#   scripts/record_test_bags.sh
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
for name in room-5x4_agents-4 empty-8-8_agents-4; do
  rm -rf "test/data/bags/$name"
  mkdir -p test/data/bags
  scripts/bringup.sh "params/$name.yaml" --speedup 4 --domain 71 --record "test/data/bags/$name" \
    --log-dir "out/record_test_bags/$name" | tail -n 1
  du -sh "test/data/bags/$name"
done
