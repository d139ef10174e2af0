#!/usr/bin/env bash
# The parametric study: deployment and retrieval at 2, 5 and 8 rev/orbit over one and two
# orbits (12 cases), planned with the search on every core, and with --fly each one also
# flown over DDS (scripts/run_maneuver.sh, one case at a time: a lockstep flight already
# keeps both cores busy).
#
#   scripts/sweep.sh [--fly] [--out DIR]
#
# Output (default DIR results/sweep): DIR/sweep.csv, DIR/sweep.md, DIR/<case>/plan.json,
# and with --fly DIR/<case>/flight/ (summary, report, figures, bag).
# Exit status 0 when every case gave a validated plan (and, with --fly, flew), else 1.
set -euo pipefail
# shellcheck source=scripts/_env.sh
source "$(dirname "${BASH_SOURCE[0]}")/_env.sh"

fly=0
out="$TF_ROOT/results/sweep"
while [ $# -gt 0 ]; do
    case "$1" in
        -h|--help) sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        --fly) fly=1; shift ;;
        --out) [ $# -ge 2 ] || { echo 'sweep.sh: --out needs a directory' >&2; exit 2; }
               out=$2; shift 2 ;;
        *) echo "sweep.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
    esac
done
tf_ensure_setup
tf_activate
mkdir -p "$out"
status=0
echo "[sweep] planning 12 cases into $out"
python -m tether_formation.tools.sweep plan "$out" --config-dir "$TF_ROOT/config" || status=1
if [ "$fly" -eq 1 ]; then
    while read -r name maneuver spin orbits; do
        if ! grep -q '"status": "converged"' "$out/$name/plan.json" 2>/dev/null; then
            echo "[sweep] $name: not flown (no validated plan)"
            continue
        fi
        echo "[sweep] flying $name"
        "$TF_ROOT/scripts/run_maneuver.sh" "$TF_ROOT/config/$maneuver.yaml" \
            --out "$out/$name/flight" "planner:spin_rate:=$spin" \
            "planner:duration_orbits:=$orbits" > "$out/$name/flight.log" 2>&1 \
            || { echo "[sweep] $name: flight failed; see $out/$name/flight.log" >&2; status=1; }
        tail -n 1 "$out/$name/flight.log"
    done < <(python -m tether_formation.tools.sweep cases)
fi
python -m tether_formation.tools.sweep table "$out"
echo "[sweep] wrote $out/sweep.csv and $out/sweep.md"
exit "$status"
