# Source me: `source scripts/env.sh` (from the repository root, after `make build`).
# Puts the venv and the colcon install space on the environment, `llm-nar` on PATH (not the node
# executables: `ros2 run llm_nar_ros <node>` starts those), the `ros2 run` stand-in only where no `ros2` is on
# PATH already (a real ros2cli is never shadowed), and keeps DDS traffic on this machine.
# AMENT_PREFIX_PATH gets the install space once and the venv prefix, whose share/ament_index holds the ROS
# wheels' packages (std_msgs, geometry_msgs, ...), so a real `ros2 pkg list` / `ros2 interface show` sees them.
_llm_nar_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ ! -f "$_llm_nar_root/install/setup.bash" ]; then
  echo "scripts/env.sh: $_llm_nar_root/install is missing: run 'make build' first" >&2
  return 1 2>/dev/null || exit 1
fi
if [ ! -f "$_llm_nar_root/.venv/bin/activate" ]; then
  echo "scripts/env.sh: $_llm_nar_root/.venv is missing: run 'make build' first (with ROS 2 Jazzy installed," \
       "source /opt/ros/jazzy/setup.bash and install/setup.bash instead: the scripts need no venv)" >&2
  return 1 2>/dev/null || exit 1
fi
_llm_nar_had_ros2="$(command -v ros2 2>/dev/null || true)"
# shellcheck disable=SC1091
source "$_llm_nar_root/.venv/bin/activate"
# colcon's setup scripts read unset variables (COLCON_TRACE): sourced from a `set -u` script (bringup.sh, with no
# ROS environment sourced before it) they would stop it. Nounset is off while they run, then as it was.
case $- in *u*) _llm_nar_nounset=1; set +u ;; *) _llm_nar_nounset= ;; esac
# shellcheck disable=SC1091
source "$_llm_nar_root/install/setup.bash"
[ -z "$_llm_nar_nounset" ] || set -u
_llm_nar_prefixes=""
for _llm_nar_p in "$_llm_nar_root/install/llm_nar_ros" ${AMENT_PREFIX_PATH//:/ } "$VIRTUAL_ENV"; do
  case ":$_llm_nar_prefixes:" in *":$_llm_nar_p:"*) ;; *) _llm_nar_prefixes="${_llm_nar_prefixes:+$_llm_nar_prefixes:}$_llm_nar_p" ;; esac
done
export AMENT_PREFIX_PATH="$_llm_nar_prefixes"
export PATH="$_llm_nar_root/install/llm_nar_ros/bin:$PATH"
[ -n "$_llm_nar_had_ros2" ] || export PATH="$_llm_nar_root/scripts/bin:$PATH"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_HOME="${ROS_HOME:-$_llm_nar_root/.ros}"
export MPLBACKEND="${MPLBACKEND:-Agg}"
unset _llm_nar_root _llm_nar_had_ros2 _llm_nar_prefixes _llm_nar_p _llm_nar_nounset
