#!/usr/bin/env bash
# The parametric study: deployment and retrieval at 2, 5 and 8 rev/orbit over one and two
# orbits, the spin-up and the despin (14 cases), planned with the search on every core,
# and with --fly each one also flown over DDS in each libration-feedback mode
# (scripts/run_maneuver.sh, one flight at a time: a lockstep flight keeps both cores busy).
#
#   scripts/sweep.sh [--fly] [--modes M,...] [--mismatch] [--cases A,B] [--out DIR]
#                    [--tag NAME --set node:name:=value ...]
#
# --fly       fly every case with a validated plan, once per mode of --modes
# --modes     the flights: libration feedback none or lqr, or lqr_replan (lqr with
#             replanning from the measured state); default none,lqr,lqr_replan
# --mismatch  fly with the simulator's masses 105, 100, 95 kg (the planner and the
#             controller assume 100 kg each); implies --fly
# --cases     fly only these cases (names as in sweep.md, e.g. deploy_s8_o1)
# --set       an override of every flight (repeatable), e.g.
#             --set 'planner:tension_bounds:=[0.05, 100.0]'; the flights are then named
#             flight_<mode>_<NAME>[_mismatch] after --tag NAME
# Output (default DIR results/sweep): DIR/sweep.csv, DIR/sweep.md, DIR/<case>/plan.json,
# and DIR/<case>/flight_<mode>[_mismatch]/ (summary, report, figures, bag) per flight.
# --fly reuses the plans already in DIR (delete them to plan again).
# Exit status 0 when every case gave a validated plan (and every flight flew), else 1.
set -euo pipefail
# shellcheck source=scripts/_env.sh
source "$(dirname "${BASH_SOURCE[0]}")/_env.sh"

usage() { tf_usage "$0"; }
fly=0
mismatch=()
only=()
extra=()
modes=none,lqr,lqr_replan
out="$TF_ROOT/results/sweep"
while [ $# -gt 0 ]; do
    case "$1" in
        -h|--help) usage; exit 0 ;;
        --fly) fly=1; shift ;;
        --mismatch) fly=1; mismatch=(--mismatch); shift ;;
        --modes) [ $# -ge 2 ] || { echo 'sweep.sh: --modes needs a list' >&2; exit 2; }
                 modes=$2; shift 2 ;;
        --cases) [ $# -ge 2 ] || { echo 'sweep.sh: --cases needs a list' >&2; exit 2; }
                 only=(--cases "$2"); shift 2 ;;
        --set) [ $# -ge 2 ] || { echo 'sweep.sh: --set needs node:name:=value' >&2; exit 2; }
               extra+=(--set "$2"); shift 2 ;;
        --tag) [ $# -ge 2 ] || { echo 'sweep.sh: --tag needs a name' >&2; exit 2; }
               extra+=(--tag "$2"); shift 2 ;;
        --out) [ $# -ge 2 ] || { echo 'sweep.sh: --out needs a directory' >&2; exit 2; }
               out=$2; shift 2 ;;
        *) echo "sweep.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
    esac
done
tf_ensure_setup
tf_activate
mkdir -p "$out"
status=0
if [ "$fly" -eq 0 ] || [ ! -f "$out/spin_up/plan.json" ]; then
    echo "[sweep] planning 14 cases into $out"
    python -m tether_formation.tools.sweep plan "$out" --config-dir "$TF_ROOT/config" || status=1
fi
if [ "$fly" -eq 1 ]; then
    python -m tether_formation.tools.sweep fly "$out" --config-dir "$TF_ROOT/config" \
        --modes "$modes" "${mismatch[@]+"${mismatch[@]}"}" "${only[@]+"${only[@]}"}" \
        "${extra[@]+"${extra[@]}"}" --script "$TF_ROOT/scripts/run_maneuver.sh" || status=1
fi
python -m tether_formation.tools.sweep table "$out"
echo "[sweep] wrote $out/sweep.csv and $out/sweep.md"
exit "$status"
