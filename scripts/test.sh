#!/usr/bin/env bash
# The tests. With no argument every tier, as CI runs them: core (no ROS), ros (nodes
# in-process), integration (processes of their own: the executables, the scripts, Dask;
# DDS between processes), lint.
#   scripts/test.sh [--fast] [pytest arguments]
#   scripts/test.sh --fast                 core, ros and lint: -m 'not integration'
#   scripts/test.sh -k station_keeping     every tier, the tests matching station_keeping
#   scripts/test.sh --fast -k planner      the fast tiers' tests matching planner
# The markers are described in pytest.ini; a -m of your own replaces the one of --fast.
# Sets up first if needed. Each run uses its own ROS_DOMAIN_ID range and localhost
# discovery, so it does not see other ROS 2 systems. The tests run on parallel workers,
# one more than the cores (TF_TEST_WORKERS=1: in one process, one after the other).
# --help prints this text; pytest's own options: .venv/bin/python -m pytest --help.
set -euo pipefail
# shellcheck source=scripts/_env.sh
source "$(dirname "${BASH_SOURCE[0]}")/_env.sh"
case "${1:-}" in -h|--help) tf_usage "$0"; exit 0 ;; esac
tf_ensure_setup
tf_activate
# Test workers (pytest-xdist): one more than the cores unless TF_TEST_WORKERS says
# otherwise, since a flight over DDS spends much of its time waiting for messages. Each
# has ten ROS domain ids of its own from TF_TEST_DOMAIN_BASE on. Domain ids above 101 can
# collide with ephemeral ports on Linux: all stay in 20..99, so at most 8 workers.
workers=${TF_TEST_WORKERS:-$(( $(nproc) + 1 ))}
if [ "$workers" -gt 8 ]; then workers=8; fi
export TF_TEST_DOMAIN_BASE=${TF_TEST_DOMAIN_BASE:-$(( (RANDOM % (9 - workers)) * 10 + 20 ))}
cd "$TF_ROOT"
args=()
# A module's tests stay on one worker: they share its fixtures (a flight flown once).
if [ "$workers" -gt 1 ]; then args=(-n "$workers" --dist loadscope); fi
for arg in "$@"; do
    if [ "$arg" = --fast ]; then
        args=(-m 'not integration' "${args[@]}")
    else
        args+=("$arg")
    fi
done
exec python -m pytest "${args[@]}"
