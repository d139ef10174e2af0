#!/usr/bin/env bash
# Fly one run: start the nodes with a parameter file, fly it, stop everything, report.
#
#   scripts/run_maneuver.sh CONFIG [--out DIR] [--start plan|measured] [--timeout SECONDS]
#                           [--respawn] [--relay] [--namespace NS]
#                           [--netns NODE=NAMESPACE ...] [name:=value ...]
#
# CONFIG   a ROS 2 parameter file (config/*.yaml). A maneuver file (one with a planner
#          section) also starts the planner: the validated plan is flown, then the final
#          lengths are held for the simulator's settle_orbits. The formation.yaml beside
#          CONFIG (config/formation.yaml: masses, orbit, L, the law) is added before it:
#          each node gets --params-file formation.yaml --params-file CONFIG, and
#          CONFIG's entries win.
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
# --namespace  run every node in the ROS namespace NS (all topics but /clock and
#          /diagnostics move with it)
# --netns  start NODE in the network namespace NAMESPACE (ip netns exec; needs root),
#          as scripts/two_hosts.sh does to put the nodes on two hosts
# name:=value        override a parameter of every node that declares it
# node:name:=value   override a parameter of one node (simulator, tension_controller,
#                    recorder, planner, and with --relay state_relay, command_relay)
# A name that the node it is aimed at does not declare is refused (exit status 2) with
# the names it does declare, in an override or in a node's section of CONFIG.
#
# Executables are started exactly as `ros2 run tether_formation <name>` would start them.
# ROS_DOMAIN_ID is random unless set; discovery stays on localhost unless
# ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise. Exit status: the simulator's (0: the run
# ended as planned, 1: a physical violation stopped it), 1 when a node exited early or
# no plan was published, 2 for a bad argument or parameter, 124 after --timeout, 130
# when interrupted. The supervisor is python -m tether_formation.flight.
set -euo pipefail
# shellcheck source=scripts/_env.sh
source "$(dirname "${BASH_SOURCE[0]}")/_env.sh"
tf_help_if_asked "$0" "$@"
tf_ensure_setup
tf_activate
exec python -m tether_formation.flight "$@"
