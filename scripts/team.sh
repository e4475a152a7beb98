#!/usr/bin/env bash
# Run a simulated team for one of the thesis scenarios: sim_node plus one
# scripts/robot.sh per robot (attitude, relative pose and fuser nodes), all in
# a fresh ROS domain, with a recorder writing a bag. Stops everything when the
# simulation ends or on Ctrl-C, then prints the demo's tables (one per
# estimator) for the bag. MAVs of the scenario are holonomic targets of the
# other robots' relative_pose_node, which get their velocity from /robotM/odom
# (in place of communication; relloc_sim.demo.relative_pose_setup).
#
#   scripts/team.sh --scenario thesis_5_4_3_repeatability --duration 60
#
# Options: --scenario NAME|FILE (default demo_3robots), --duration S (60),
#          --seed K (1), --rate X (1 = real time), --domain D (random 150..199),
#          --team-key FILE, --out DIR (results/team; a timestamped run folder
#          with bag/, metrics.md, summary.png is made inside), --log-dir DIR
#          (the run folder's logs/)
# Scenarios: ls relloc_sim/config/scenarios/
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

die() { echo "team.sh: error: $*" >&2; exit 2; }
SCENARIO=demo_3robots DURATION=60 SEED=1 RATE=1 DOMAIN="" KEY="" LOGDIR="" OUT="results/team"
while [ $# -gt 0 ]; do
  case "$1" in
    --scenario|--duration|--seed|--rate|--domain|--team-key|--log-dir|--out)
      [ $# -ge 2 ] || die "$1 needs a value (see --help)" ;;&
    --scenario) SCENARIO="$2"; shift 2 ;;
    --duration) DURATION="$2"; shift 2 ;;
    --seed) SEED="$2"; shift 2 ;;
    --rate) RATE="$2"; shift 2 ;;
    --domain) DOMAIN="$2"; shift 2 ;;
    --team-key) KEY="$2"; shift 2 ;;
    --log-dir) LOGDIR="$2"; shift 2 ;;
    --out) OUT="$2"; shift 2 ;;
    -h|--help) sed -n '2,17p' "$0"; exit 0 ;;
    *) die "unknown option $1 (see --help)" ;;
  esac
done
if [ -n "$DOMAIN" ]; then
  [[ "$DOMAIN" =~ ^[0-9]+$ ]] && [ "$DOMAIN" -le 232 ] || die "--domain must be an integer 0..232, got '$DOMAIN'"
fi
[ -z "$KEY" ] || [ -r "$KEY" ] || die "--team-key $KEY: no such readable file"

"$ROOT/scripts/setup.sh" >/dev/null
# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"
team_py() { python -c 'import sys; from relloc_sim.demo import team_main; sys.exit(team_main(sys.argv[1:]))' "$@"; }
RUNARGS=(--scenario "$SCENARIO" --duration "$DURATION" --seed "$SEED" --rate "$RATE")
# Checks every argument (the scenario by loading it) before anything starts;
# prints IDS, SPEC ("<id>:<MAV ids>" per robot) and TOPICS (what the bag records).
PLAN="$(team_py plan "${RUNARGS[@]}")" || exit 2
eval "$PLAN"

export ROS_DOMAIN_ID="${DOMAIN:-$(( 150 + RANDOM % 50 ))}"
RUN="$OUT/$(date +%Y%m%d-%H%M%S)"
LOGDIR="${LOGDIR:-$RUN/logs}"
mkdir -p "$RUN" "$LOGDIR"
# each robot's attitude_node configured for the simulated IMU (not the shipped BROAD figures)
team_py params "$RUN/team_params.yaml" "${RUNARGS[@]}"
echo "[team] scenario $SCENARIO, robots $IDS, ROS_DOMAIN_ID=$ROS_DOMAIN_ID, run folder $RUN, logs in $LOGDIR"

# shellcheck disable=SC1091
source "$ROOT/scripts/lib/procs.sh"
cleanup() {
  trap - INT TERM EXIT
  relloc_stop_all 100
  echo "[team] stopped"
}
trap 'cleanup; exit 130' INT TERM
trap cleanup EXIT

# shellcheck disable=SC2086  # TOPICS is a word list
relloc_spawn "$LOGDIR/recorder.log" "$ROOT/install/relloc_sim/lib/relloc_sim/record" \
  $TOPICS -o "$RUN/bag" --timestamps header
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
    --nodes attitude,relpose,fuser --sim-time --log-dir "$LOGDIR/robot$id" \
    --params "$RUN/team_params.yaml" "${extra[@]}"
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
cleanup
trap 'exit 130' INT TERM
if [ "$rc" -ne 0 ]; then
  echo "[team] the simulator failed: see $LOGDIR/sim_node.log" >&2
  exit "$rc"
fi
team_py finish "$RUN/bag" "${RUNARGS[@]}" || exit $?
echo "[team] bag $RUN/bag, tables $RUN/metrics.md, summary plot $RUN/summary.png"
