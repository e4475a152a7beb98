#!/usr/bin/env bash
# Run a simulated team for one of the thesis scenarios: sim_node plus one
# scripts/robot.sh per robot (attitude, relative pose and fuser nodes), all in
# a fresh ROS domain. Stops everything when the simulation ends or on Ctrl-C.
# MAVs of the scenario are holonomic targets of the other robots'
# relative_pose_node, which get their velocity from /robotM/odom (in place of
# communication; relloc_sim.demo.relative_pose_setup).
#
#   scripts/team.sh --scenario thesis_5_4_3_repeatability --duration 60
#
# Options: --scenario NAME|FILE (default demo_3robots), --duration S (60),
#          --seed K (1), --rate X (1 = real time), --domain D (random 150..199),
#          --team-key FILE, --log-dir DIR (log/team-<scenario>)
# Scenarios: ls relloc_sim/config/scenarios/
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

SCENARIO=demo_3robots DURATION=60 SEED=1 RATE=1 DOMAIN="" KEY="" LOGDIR=""
while [ $# -gt 0 ]; do
  case "$1" in
    --scenario) SCENARIO="$2"; shift 2 ;;
    --duration) DURATION="$2"; shift 2 ;;
    --seed) SEED="$2"; shift 2 ;;
    --rate) RATE="$2"; shift 2 ;;
    --domain) DOMAIN="$2"; shift 2 ;;
    --team-key) KEY="$2"; shift 2 ;;
    --log-dir) LOGDIR="$2"; shift 2 ;;
    -h|--help) sed -n '2,14p' "$0"; exit 0 ;;
    *) echo "team.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done

"$ROOT/scripts/setup.sh" >/dev/null
# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"
export ROS_DOMAIN_ID="${DOMAIN:-$(( 150 + RANDOM % 50 ))}"
LOGDIR="${LOGDIR:-$ROOT/log/team-$(basename "$SCENARIO" .yaml)}"
mkdir -p "$LOGDIR"

IDS="$(python -c "import sys; from relloc_sim.core.scenario import load_scenario; print(' '.join(str(r.id) for r in load_scenario(sys.argv[1]).robots))" "$SCENARIO")" \
  || { echo "team.sh: cannot load scenario $SCENARIO" >&2; exit 2; }
SPEC="$(python -c "import sys; from relloc_sim.demo import team_relpose_spec; print(team_relpose_spec(sys.argv[1]))" "$SCENARIO")" \
  || { echo "team.sh: cannot load scenario $SCENARIO" >&2; exit 2; }
echo "[team] scenario $SCENARIO, robots $IDS, ROS_DOMAIN_ID=$ROS_DOMAIN_ID, logs in $LOGDIR"

# shellcheck disable=SC1091
source "$ROOT/scripts/lib/procs.sh"
cleanup() {
  trap - INT TERM EXIT
  relloc_stop_all 100
  echo "[team] stopped"
}
trap 'cleanup; exit 130' INT TERM
trap cleanup EXIT

for id in $IDS; do
  extra=()
  [ -n "$KEY" ] && extra+=(--team-key "$KEY")
  for entry in $SPEC; do  # "<id>:<MAV ids>"
    mavs="${entry#*:}"
    if [ "${entry%%:*}" = "$id" ] && [ -n "$mavs" ]; then
      extra+=(--holonomic-targets "$mavs" --target-odom "$mavs" --target-odom-remap '/robot{id}/odom')
    fi
  done
  relloc_spawn "$LOGDIR/robot$id.log" "$ROOT/scripts/robot.sh" --id "$id" \
    --nodes attitude,relpose,fuser --sim-time --log-dir "$LOGDIR/robot$id" "${extra[@]}"
done
relloc_spawn "$LOGDIR/sim_node.log" "$ROOT/install/relloc_sim/lib/relloc_sim/sim_node" --ros-args \
  -p "scenario:=$SCENARIO" -p "seed:=$SEED" -p "rate_factor:=$RATE" \
  -p "duration:=$DURATION" -p exit_when_done:=true -p start_delay_s:=2.0
SIM="${RELLOC_PIDS[-1]}"
echo "[team] running; Ctrl-C to stop early"
set +e
wait "$SIM"
rc=$?
set -e
echo "[team] simulation finished (code $rc)"
exit "$rc"
