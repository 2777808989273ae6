# Source this file (". ./env.sh") for the project environment: the venv, the built
# workspace and DDS settings that keep all traffic on this machine.
# Run scripts/setup.sh once first.
_mira_root=$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")" && pwd)
if [ ! -f "$_mira_root/ros2_ws/install/setup.bash" ]; then
  echo "env.sh: workspace not built yet; run $_mira_root/scripts/setup.sh" >&2
  return 1 2>/dev/null || exit 1
fi
export VIRTUAL_ENV="$_mira_root/.venv"
# setup.bash is not safe under `set -u` (COLCON_TRACE is unbound).
case $- in *u*) _mira_had_u=1; set +u ;; *) _mira_had_u= ;; esac
# shellcheck disable=SC1091
. "$_mira_root/ros2_ws/install/setup.bash"
[ -n "$_mira_had_u" ] && set -u
# No ros2 CLI in the pip environment: scripts/bin/ros2 provides `ros2 run`.
if ! command -v ros2 >/dev/null 2>&1; then export PATH="$_mira_root/scripts/bin:$PATH"; fi
export MIRA_ROOT="$_mira_root"
# Fast DDS multicasts discovery off the machine by default: keep it on localhost.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# One domain per checkout unless the caller chose one (tests pick their own per run).
if [ -z "${ROS_DOMAIN_ID:-}" ]; then
  ROS_DOMAIN_ID=$(( $(printf '%s' "$_mira_root" | cksum | cut -d' ' -f1) % 100 + 1 ))
  export ROS_DOMAIN_ID
fi
# Two OpenMP threads spin-wait and stall each other when another process is busy.
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-PASSIVE}
unset _mira_root _mira_had_u
