#!/usr/bin/env bash
# Plan a maneuver offline (no DDS): search, refine, validate, write plan.json and figures.
#   scripts/plan.sh CONFIG [--out DIR] [name:=value ...]
# CONFIG is a maneuver parameter file (config/spin_up.yaml, ...); the planner section and
# the shared /** section are read, after those of the formation.yaml beside CONFIG
# (config/formation.yaml), as the nodes get them. Output: DIR/plan.json,
# DIR/plan_histories.png, DIR/plan_shapes.png (default DIR: results/plan/<config name>).
# Exit status: 0 validated plan, 1 no validated plan, 2 bad arguments or configuration,
# 130 interrupted (Ctrl-C).
set -euo pipefail
# shellcheck source=scripts/_env.sh
source "$(dirname "${BASH_SOURCE[0]}")/_env.sh"
if [ $# -eq 0 ] || [ "$1" = -h ] || [ "$1" = --help ]; then
    tf_usage "$0"
    [ $# -eq 0 ] && exit 2 || exit 0
fi
[ -f "$1" ] || { echo "plan.sh: CONFIG '$1' does not exist" >&2; exit 2; }
tf_ensure_setup
tf_activate
exec python -m tether_formation.tools.plan_cli "$@"
