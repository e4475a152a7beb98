#!/usr/bin/env bash
# Start the relloc nodes of ONE robot, each as its own process in namespace
# /robot<ID>: what a user runs on every real robot (or in a simulated team).
#
#   scripts/robot.sh --id 2 --port /dev/ttyUSB0 [--params my_robot.yaml]
#   scripts/robot.sh --id 2 --nodes attitude,relpose,fuser --sim-time   # fed by sim_node
#
# Options
#   --id N            robot id (namespace /robotN), required
#   --nodes LIST      comma list of: sensor, attitude, relpose, fuser, selfloc (with selfloc,
#                     fuser_node gets await_self_pose true and selfloc_node.yaml's odom_latency)
#                     (default: sensor,attitude,relpose,fuser)
#   --port DEV        serial port of the sensor node / XBee (sensor_node's 'port')
#   --params FILE     extra ROS params file applied to every node after the
#                     package defaults (use node names or /** as YAML keys)
#   --team-key FILE   team key file for authenticated track exchange
#   --sim-time        use_sim_time:=true (when a simulator publishes /clock)
#   --domain D        ROS_DOMAIN_ID (default: keep the environment's)
#   --log-dir DIR     where each node's output goes (default log/robot<ID>)
#   --ros2-run        start nodes with 'ros2 run' (full ROS 2 install)
#   --holonomic-targets LIST  comma list of target ids that move holonomically (MAVs):
#                     relative_pose_node holonomic_target_ids (no v_iy = 0 for them)
#   --target-odom LIST  comma list of target ids whose velocity arrives on
#                     relloc/target_odom/robot<M> (target_odom_ids); needed for the heading
#                     of a holonomic target (thesis Table 3.3). On real robots a relay
#                     publishes the velocity communicated by robot M there.
#   --target-odom-remap FMT  remap relloc/target_odom/robot<M> to FMT with {id} = M, e.g.
#                     '/robot{id}/odom' in a simulated team (stands in for communication)
#
# Ctrl-C (or SIGTERM) stops every node: SIGTERM (a clean rclpy shutdown), SIGKILL after 8 s.
# If one node dies the others are stopped too and the exit code is non-zero.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

ID="" NODES="sensor,attitude,relpose,fuser" PORT="" PARAMS="" KEY="" SIMTIME=0
DOMAIN="" LOGDIR="" USE_ROS2=0 HOLO="" TODOM="" TODOM_FMT=""
while [ $# -gt 0 ]; do
  case "$1" in
    --id) ID="$2"; shift 2 ;;
    --nodes) NODES="$2"; shift 2 ;;
    --port) PORT="$2"; shift 2 ;;
    --params) PARAMS="$2"; shift 2 ;;
    --team-key) KEY="$2"; shift 2 ;;
    --sim-time) SIMTIME=1; shift ;;
    --domain) DOMAIN="$2"; shift 2 ;;
    --log-dir) LOGDIR="$2"; shift 2 ;;
    --ros2-run) USE_ROS2=1; shift ;;
    --holonomic-targets) HOLO="$2"; shift 2 ;;
    --target-odom) TODOM="$2"; shift 2 ;;
    --target-odom-remap) TODOM_FMT="$2"; shift 2 ;;
    -h|--help) sed -n '2,30p' "$0"; exit 0 ;;
    *) echo "robot.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
[[ "$ID" =~ ^[0-9]+$ ]] && [ "$ID" -ge 1 ] && [ "$ID" -le 65535 ] \
  || { echo "robot.sh: --id must be an integer 1..65535" >&2; exit 2; }
[ -z "$PARAMS" ] || [ -f "$PARAMS" ] || { echo "robot.sh: params file $PARAMS not found" >&2; exit 2; }
[ -z "$KEY" ] || [ -f "$KEY" ] || { echo "robot.sh: team key file $KEY not found" >&2; exit 2; }
for list in "$HOLO" "$TODOM"; do
  [ -z "$list" ] || [[ "$list" =~ ^[0-9]+(,[0-9]+)*$ ]] \
    || { echo "robot.sh: target id lists are comma-separated integers, got '$list'" >&2; exit 2; }
done

if [ "$USE_ROS2" = 0 ] && [ -z "${RELLOC_ROOT:-}" ]; then
  "$ROOT/scripts/setup.sh" >/dev/null
  # shellcheck disable=SC1091
  source "$ROOT/scripts/env.sh"
fi
[ -z "$DOMAIN" ] || export ROS_DOMAIN_ID="$DOMAIN"
LOGDIR="${LOGDIR:-$ROOT/log/robot$ID}"
mkdir -p "$LOGDIR"
NS="/robot$ID"

# shellcheck disable=SC1091
source "$ROOT/scripts/lib/procs.sh"
declare -a NAMES=()

start_node() {  # start_node <label> <package> <executable> [extra ros args...]
  local label="$1" pkg="$2" exe="$3"; shift 3
  local defaults
  defaults="$(ls "$ROOT/$pkg/config/$exe.yaml" 2>/dev/null || true)"
  local args=(--ros-args -r "__ns:=$NS")
  [ -n "$defaults" ] && args+=(--params-file "$defaults")
  [ -n "${WIRING:-}" ] && args+=(--params-file "$WIRING")
  [ -n "$PARAMS" ] && args+=(--params-file "$PARAMS")
  [ "$SIMTIME" = 1 ] && args+=(-p use_sim_time:=true)
  args+=("$@")
  local cmd
  if [ "$USE_ROS2" = 1 ]; then
    cmd=(ros2 run "$pkg" "$exe")
  else
    cmd=("$ROOT/install/$pkg/lib/$pkg/$exe")
    [ -x "${cmd[0]}" ] || { echo "robot.sh: ${cmd[0]} missing: run scripts/setup.sh" >&2; exit 1; }
  fi
  relloc_spawn "$LOGDIR/$label.log" "${cmd[@]}" "${args[@]}"
  NAMES+=("$label")
  echo "[robot$ID] started $label (pid ${RELLOC_PIDS[-1]}, log $LOGDIR/$label.log)"
}

stop_all() {
  trap - INT TERM EXIT
  relloc_stop_all 80
  echo "[robot$ID] all nodes stopped"
}
trap 'stop_all; exit 130' INT TERM
trap 'stop_all' EXIT

IFS=',' read -r -a WANT <<< "$NODES"
for n in "${WANT[@]}"; do
  case "$n" in
    sensor)
      extra=(-p "robot_id:=$ID")
      [ -n "$PORT" ] && extra+=(-p "port:=$PORT")
      start_node sensor_node relloc_sensor_driver sensor_node "${extra[@]}" ;;
    attitude) start_node attitude_node relloc_filters attitude_node ;;
    relpose)
      extra=(-p "robot_id:=$ID")
      [ -n "$HOLO" ] && extra+=(-p "holonomic_target_ids:=[$HOLO]")
      if [ -n "$TODOM" ]; then
        extra+=(-p "target_odom_ids:=[$TODOM]")
        if [ -n "$TODOM_FMT" ]; then
          IFS=',' read -r -a TIDS <<< "$TODOM"
          for m in "${TIDS[@]}"; do extra+=(-r "relloc/target_odom/robot$m:=${TODOM_FMT//\{id\}/$m}"); done
        fi
      fi
      start_node relative_pose_node relloc_filters relative_pose_node "${extra[@]}" ;;
    fuser)
      extra=(-p "robot_id:=$ID")
      [ -n "$KEY" ] && extra+=(-p "team_key_file:=$KEY")
      WIRING=""
      if [[ ",$NODES," == *,selfloc,* ]]; then
        # with selfloc_node the fuser waits for the first self pose and dates odometry
        # as selfloc_node does (its shipped odom_latency); --params may override both
        WIRING="$LOGDIR/fuser_selfloc_wiring.yaml"
        latency="$(sed -n 's/^ *odom_latency: *\([0-9.eE+-]*\).*/\1/p' \
          "$ROOT/relloc_fuser/config/selfloc_node.yaml" | head -n 1)"
        printf '/**:\n  ros__parameters:\n    await_self_pose: true\n    odom_latency: %s\n' \
          "${latency:-0.0}" > "$WIRING"
      fi
      start_node fuser_node relloc_fuser fuser_node "${extra[@]}"
      WIRING="" ;;
    selfloc) start_node selfloc_node relloc_fuser selfloc_node -p "robot_id:=$ID" ;;
    *) echo "robot.sh: unknown node '$n' (sensor, attitude, relpose, fuser, selfloc)" >&2; exit 2 ;;
  esac
done

# Wait until any node exits (then stop the rest) or we are interrupted.
set +e
wait -n "${RELLOC_PIDS[@]}"
rc=$?
set -e
for i in "${!RELLOC_PIDS[@]}"; do
  if ! kill -0 "${RELLOC_PIDS[$i]}" 2>/dev/null; then
    echo "[robot$ID] ${NAMES[$i]} exited (code $rc); stopping the others. Last lines:" >&2
    tail -n 10 "$LOGDIR/${NAMES[$i]}.log" >&2 || true
  fi
done
exit $(( rc == 0 ? 1 : rc ))
