# Source me: `source scripts/env.sh` (from the repository root, after `make build`).
# Puts the venv, the colcon install space and the `ros2 run` stand-in on the environment, and keeps
# DDS traffic on this machine.
_llm_nar_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ ! -f "$_llm_nar_root/install/setup.bash" ]; then
  echo "scripts/env.sh: $_llm_nar_root/install is missing: run 'make build' first" >&2
  return 1 2>/dev/null || exit 1
fi
# shellcheck disable=SC1091
source "$_llm_nar_root/.venv/bin/activate"
# shellcheck disable=SC1091
source "$_llm_nar_root/install/setup.bash"
export AMENT_PREFIX_PATH="$_llm_nar_root/install/llm_nar_ros${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export PATH="$_llm_nar_root/scripts/bin:$_llm_nar_root/install/llm_nar_ros/lib/llm_nar_ros:$PATH"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_HOME="${ROS_HOME:-$_llm_nar_root/.ros}"
export MPLBACKEND="${MPLBACKEND:-Agg}"
unset _llm_nar_root
