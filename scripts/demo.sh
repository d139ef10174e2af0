#!/usr/bin/env bash
# The main job on the default setup (sets up first if needed): deploy the formation from
# 0.1 L to L = 10 km at 2 rev/orbit in one orbit at 500 km (config/deploy.yaml).
#
#   scripts/demo.sh [--start plan|measured] [run_maneuver.sh options and overrides]
#
# The planner, simulator, tension controller and recorder run as separate processes over
# DDS. By default the simulator starts from the plan's first state (--start plan), so the
# flight begins in the optimal orientation the planner chose; then a quarter orbit of
# station keeping follows. Progress of the planner and of the simulation shows on the
# terminal. Results in results/demo/: report.md (read this first), summary.json,
# plan.json, flight_histories.png, flight_shapes.png, bag/ (rosbag2, MCAP) and logs/.
set -euo pipefail
# shellcheck source=scripts/_env.sh
source "$(dirname "${BASH_SOURCE[0]}")/_env.sh"
case "${1:-}" in -h|--help) tf_usage "$0"; exit 0 ;; esac
tf_ensure_setup
"$TF_ROOT/scripts/run_maneuver.sh" "$TF_ROOT/config/deploy.yaml" \
    --out "$TF_ROOT/results/demo" "$@"
echo "[demo] report: $TF_ROOT/results/demo/report.md"
