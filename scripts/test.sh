#!/usr/bin/env bash
# All tests: core (no ROS), nodes in-process, integration with separate processes, lint.
#   scripts/test.sh [pytest arguments]     e.g. scripts/test.sh -k station_keeping
# Sets up first if needed. Each run uses its own ROS_DOMAIN_ID range and localhost
# discovery, so it does not see other ROS 2 systems. --help prints this text; pytest's own
# options: .venv/bin/python -m pytest --help.
set -euo pipefail
# shellcheck source=scripts/_env.sh
source "$(dirname "${BASH_SOURCE[0]}")/_env.sh"
case "${1:-}" in -h|--help) tf_usage "$0"; exit 0 ;; esac
tf_ensure_setup
tf_activate
# Domain ids above 101 can collide with ephemeral ports on Linux: stay in 20..99.
export TF_TEST_DOMAIN_BASE=${TF_TEST_DOMAIN_BASE:-$(( (RANDOM % 8) * 10 + 20 ))}
cd "$TF_ROOT"
exec python -m pytest "$@"
