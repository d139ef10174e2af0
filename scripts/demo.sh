#!/usr/bin/env bash
# The main job on the default setup (sets up first if needed).
# Until the planner exists, the demo flies station keeping: an equilateral triangle of
# 10 km tethers spinning at 2 rev/orbit at 500 km, held for two orbits in lockstep.
# Results: results/demo/summary.json and results/demo/logs/.
set -euo pipefail
# shellcheck source=scripts/_env.sh
source "$(dirname "${BASH_SOURCE[0]}")/_env.sh"
tf_ensure_setup
exec "$TF_ROOT/scripts/run_maneuver.sh" "$TF_ROOT/config/station_keeping.yaml" \
    --out "$TF_ROOT/results/demo" "$@"
