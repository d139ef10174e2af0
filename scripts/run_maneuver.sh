#!/usr/bin/env bash
# Fly one run: start the nodes with a parameter file, fly it, stop everything, report.
#
#   scripts/run_maneuver.sh CONFIG [--out DIR] [--start plan|measured] [--timeout SECONDS]
#                           [--respawn] [--relay] [--netns NODE=NAMESPACE ...]
#                           [name:=value ...]
#
# CONFIG   a ROS 2 parameter file (config/*.yaml). A maneuver file (one with a planner
#          section) also starts the planner: the validated plan is flown, then the final
#          lengths are held for the simulator's settle_time_s.
# --out    output directory (default results/<config name>): summary.json, bag/ (rosbag2,
#          MCAP), logs/, and for maneuvers plan.json, report.md and the flight figures
# --start  plan (default): the simulator starts from the plan's first state;
#          measured: the planner plans from the simulator's (held) initial state
# --timeout  wall-time limit of the run in seconds (default 1800)
# --respawn  restart the tension controller when it exits during the run (as launch's
#          respawn does; it resumes the latched plan); without it the run stops
# --relay  put a fault_relay on each side of the controller: state_relay carries
#          formation/state to it, command_relay its formation/tension_cmd back; set
#          their faults like other parameters, e.g. state_relay:loss:=0.1 (the recorder
#          sees the states sent and the commands delivered)
# --netns  start NODE in the network namespace NAMESPACE (ip netns exec; needs root),
#          as scripts/two_hosts.sh does to put the nodes on two hosts
# name:=value        override a parameter of every node that declares it
# node:name:=value   override a parameter of one node (simulator, tension_controller,
#                    recorder, planner)
#
# Executables are started exactly as `ros2 run tether_formation <name>` would start them.
# ROS_DOMAIN_ID is random unless set; discovery stays on localhost unless
# ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise.
set -euo pipefail
# shellcheck source=scripts/_env.sh
source "$(dirname "${BASH_SOURCE[0]}")/_env.sh"

usage() { tf_usage "$0"; }
die() { echo "run_maneuver.sh: $*" >&2; exit 2; }

config=''
out=''
timeout_s=1800
start_mode=plan
respawn=false
relay=false
declare -A netns=()
overrides=()
while [ $# -gt 0 ]; do
    case "$1" in
        -h|--help) usage; exit 0 ;;
        --out) [ $# -ge 2 ] || die '--out needs a directory'; out=$2; shift 2 ;;
        --start)
            [ $# -ge 2 ] || die '--start needs plan or measured'
            case "$2" in plan|measured) start_mode=$2 ;;
                *) die "--start: '$2' is neither plan nor measured" ;; esac
            shift 2 ;;
        --timeout)
            [ $# -ge 2 ] || die '--timeout needs a number of seconds'
            [[ "$2" =~ ^[0-9]+$ ]] && [ "$2" -gt 0 ] || die "--timeout: '$2' is not a positive integer"
            timeout_s=$2; shift 2 ;;
        --respawn) respawn=true; shift ;;
        --relay) relay=true; shift ;;
        --netns)
            [[ $# -ge 2 && "$2" =~ ^([a-z_]+)=([A-Za-z0-9_.-]+)$ ]] \
                || die '--netns needs NODE=NAMESPACE'
            netns[${BASH_REMATCH[1]}]=${BASH_REMATCH[2]}; shift 2 ;;
        --*) die "unknown option '$1' (see --help)" ;;
        *:=*)
            [[ "$1" =~ ^([a-z_]+:)?[A-Za-z_][A-Za-z0-9_.]*:=.+$ ]] \
                || die "override '$1' is not name:=value or node:name:=value"
            overrides+=("$1"); shift ;;
        *)
            [ -z "$config" ] || die "more than one CONFIG given ('$config', '$1')"
            config=$1; shift ;;
    esac
done
[ -n "$config" ] || { usage >&2; die 'CONFIG is required'; }
[ -f "$config" ] || die "CONFIG '$config' does not exist"
config=$(cd "$(dirname "$config")" && pwd)/$(basename "$config")
[ -n "$out" ] || out="$TF_ROOT/results/$(basename "$config" .yaml)"
mkdir -p "$out/logs"
out=$(cd "$out" && pwd)
# The directory belongs to this script: a bag from an earlier run into it is replaced.
rm -rf "$out/bag"

tf_ensure_setup
tf_activate
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(tf_random_domain)}

# A maneuver file has a planner section naming the maneuver.
maneuver=$(python - "$config" <<'PY'
import sys, yaml
with open(sys.argv[1], encoding='utf-8') as f:
    doc = yaml.safe_load(f) or {}
params = (doc.get('planner') or {}).get('ros__parameters') or {}
print(params.get('maneuver', ''))
PY
) || die "CONFIG '$config' is not a readable YAML parameter file"
nodes=(recorder tension_controller simulator)
[ -z "$maneuver" ] || nodes=(recorder planner tension_controller simulator)
# Every listener (controller or its relay, recorder and planner) must see the first state.
listeners=$((${#nodes[@]} - 1))
! $relay || nodes=(state_relay command_relay "${nodes[@]}")
# Node-specific entries win over wildcard ones in ROS parameter files, so each override
# is written into the section of every node it applies to.
ovr="$out/overrides.yaml"
{
    echo "# Written by run_maneuver.sh: command-line overrides of $(basename "$config")."
    for node in "${nodes[@]}"; do
        lines=()
        [ "$node" = recorder ] && lines+=("    output_dir: '$out'")
        [ "$node" = simulator ] && lines+=("    start_after_subscribers: $listeners")
        if [ -n "$maneuver" ]; then
            case "$node" in
                planner) lines+=("    plan_file: '$out/plan.json'"
                                 "    start_from: $([ "$start_mode" = plan ] && echo config || echo measured)") ;;
                simulator) lines+=("    stop_after_plan: true"
                                   "    initial.source: $([ "$start_mode" = plan ] && echo plan || echo config)") ;;
                tension_controller) lines+=("    wait_for_plan: true") ;;
            esac
        fi
        for o in "${overrides[@]+"${overrides[@]}"}"; do
            target=''
            rule=$o
            if [[ "$o" =~ ^([a-z_]+):(.+:=.+)$ ]]; then
                target=${BASH_REMATCH[1]}
                rule=${BASH_REMATCH[2]}
            fi
            if [ -z "$target" ] || [ "$target" = "$node" ]; then
                lines+=("    ${rule%%:=*}: ${rule#*:=}")
            fi
        done
        if [ ${#lines[@]} -gt 0 ]; then
            printf '%s:\n  ros__parameters:\n' "$node"
            printf '%s\n' "${lines[@]}"
        fi
    done
} > "$ovr"
for node in "${!netns[@]}"; do
    case " ${nodes[*]} " in *" $node "*) ;; *)
        die "--netns names unknown node '$node' (one of: ${nodes[*]})" ;; esac
    ip netns exec "${netns[$node]}" true 2>/dev/null \
        || die "--netns $node=${netns[$node]}: no such network namespace (or not root)"
done
for o in "${overrides[@]+"${overrides[@]}"}"; do
    if [[ "$o" =~ ^([a-z_]+):.+:=.+$ ]]; then
        case " ${nodes[*]} " in *" ${BASH_REMATCH[1]} "*) ;; *)
            die "override '$o' names unknown node '${BASH_REMATCH[1]}' (one of: ${nodes[*]})" ;;
        esac
    fi
done

declare -A pids=()
recover_bag() {
    # A recorder killed before it closed the bag leaves no metadata.yaml: rebuild it.
    if [ -d "$out/bag" ] && [ ! -f "$out/bag/metadata.yaml" ]; then
        python -m tether_formation.tools.bag_reindex "$out/bag" >&2 || true
    fi
}
stop_all() {
    # SIGINT first so that every node flushes its records, then a bounded wait.
    local name
    for name in "$@"; do
        [ -n "${pids[$name]:-}" ] && kill -INT "${pids[$name]}" 2>/dev/null || true
    done
    for name in "$@"; do
        local pid=${pids[$name]:-}
        [ -n "$pid" ] || continue
        for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        if kill -0 "$pid" 2>/dev/null; then
            echo "run_maneuver.sh: $name did not stop within 10 s; killing it" >&2
            kill -KILL "$pid" 2>/dev/null || true
        fi
        wait "$pid" 2>/dev/null || true
    done
    recover_bag
}
# The simulator first, so that no new step starts while the others flush their records.
stop_order=(simulator tension_controller planner recorder state_relay command_relay)
interrupted() {
    echo "run_maneuver.sh: interrupted; stopping the nodes" >&2
    stop_all "${stop_order[@]}"
    exit 130
}
trap interrupted INT TERM

args=(--ros-args --params-file "$config" --params-file "$ovr")
echo "[run] $(basename "$config") -> $out (ROS_DOMAIN_ID=$ROS_DOMAIN_ID)"
start_node() {
    # A respawned node appends to its log.
    local node=$1 exe=$1
    local extra=() prefix=()
    [ -z "${netns[$node]:-}" ] || prefix=(ip netns exec "${netns[$node]}")
    case "$node" in
        state_relay) exe=fault_relay
            extra=(-r __node:=state_relay -r input:=formation/state
                   -r output:=relayed/formation/state) ;;
        command_relay) exe=fault_relay
            extra=(-r __node:=command_relay -r input:=relayed/formation/tension_cmd
                   -r output:=formation/tension_cmd) ;;
        tension_controller) ! $relay || extra=(-r formation/state:=relayed/formation/state
                   -r formation/tension_cmd:=relayed/formation/tension_cmd) ;;
    esac
    if [ "$node" = simulator ] || [ "$node" = planner ]; then
        # Progress lines of the planner and the simulator go to the terminal too.
        "${prefix[@]+"${prefix[@]}"}" "$(tf_exe "$exe")" "${args[@]}" \
            "${extra[@]+"${extra[@]}"}" > >(tee -a "$out/logs/$node.log") 2>&1 &
    else
        "${prefix[@]+"${prefix[@]}"}" "$(tf_exe "$exe")" "${args[@]}" \
            "${extra[@]+"${extra[@]}"}" >> "$out/logs/$node.log" 2>&1 &
    fi
    pids[$node]=$!
}
for node in "${nodes[@]}"; do
    : > "$out/logs/$node.log"
    start_node "$node"
done

start=$SECONDS
sim_rc=''
while [ -z "$sim_rc" ]; do
    if ! kill -0 "${pids[simulator]}" 2>/dev/null; then
        sim_rc=0
        wait "${pids[simulator]}" || sim_rc=$?
        break
    fi
    for node in "${nodes[@]}"; do
        [ "$node" != simulator ] && [ -n "${pids[$node]}" ] || continue
        if ! kill -0 "${pids[$node]}" 2>/dev/null; then
            wait "${pids[$node]}" && rc=0 || rc=$?
            pids[$node]=''
            if $respawn && [ "$node" = tension_controller ]; then
                echo "run_maneuver.sh: $node exited (status $rc); restarting it (--respawn)" >&2
                start_node "$node"
            elif [ "$node" != recorder ] || [ "$rc" -ne 0 ]; then
                echo "run_maneuver.sh: $node exited early (status $rc); see $out/logs/$node.log" >&2
                tail -n 5 "$out/logs/$node.log" >&2 || true
                stop_all "${stop_order[@]}"
                exit 1
            fi
        fi
    done
    # Without a validated plan the flight never starts: stop at once.
    if [ -n "$maneuver" ] && [ ! -f "$out/plan.json" ] \
            && failure=$(grep -m1 'not published:' "$out/logs/planner.log"); then
        echo "run_maneuver.sh: no validated plan, nothing to fly: ${failure#*\]: }" >&2
        stop_all "${stop_order[@]}"
        exit 1
    fi
    if [ $((SECONDS - start)) -ge "$timeout_s" ]; then
        echo "run_maneuver.sh: run exceeded --timeout $timeout_s s; stopping" >&2
        stop_all "${stop_order[@]}"
        exit 124
    fi
    sleep 0.2
done
pids[simulator]=''

# The recorder stops by itself once it has the simulator's final state.
for _ in $(seq 100); do kill -0 "${pids[recorder]}" 2>/dev/null || break; sleep 0.1; done
stop_all recorder tension_controller planner state_relay command_relay
trap - INT TERM

if [ "$sim_rc" -eq 2 ]; then
    echo "run_maneuver.sh: the simulator rejected its parameters:" >&2
    grep -h FATAL "$out"/logs/*.log >&2 || true
    exit 2
fi
if [ ! -f "$out/summary.json" ]; then
    echo "run_maneuver.sh: no summary was written; see $out/logs" >&2
    exit 1
fi
python - "$out/summary.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
f = s.get('final_state') or {}
print(f"[run] {s.get('run_state')}: {s.get('steps')} steps, {s.get('sim_time_s', 0):.1f} s "
      f"simulated in {s.get('wall_time_s', 0):.1f} s wall")
if f:
    print(f"[run] final lengths {[round(v, 6) for v in f['lengths']]} L, spin rates "
          f"{[round(v, 6) for v in f['spin_rates']]} rev/orbit; max length error "
          f"{max(s['max_length_error']):.3e} L")
if s.get('halt_reason'):
    print(f"[run] halted: {s['halt_reason']}")
print(f'[run] summary: {sys.argv[1]}')
PY
if [ -n "$maneuver" ]; then
    if [ ! -f "$out/plan.json" ]; then
        echo "run_maneuver.sh: the planner published no plan; see $out/logs/planner.log" >&2
        exit 1
    fi
    python -m tether_formation.tools.flight_report "$out" --start "$start_mode" || exit 1
fi
exit "$sim_rc"
