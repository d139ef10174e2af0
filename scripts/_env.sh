# Sourced by the other scripts: paths, the venv, the built workspace and DDS isolation.
# shellcheck shell=bash
TF_ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
TF_VENV=${TF_VENV:-$TF_ROOT/.venv}
export TF_ROOT TF_VENV

tf_usage() {
    # A script's usage is its header: the comment lines after the shebang, up to the
    # first line that is not a comment.
    awk 'NR == 1 { next } /^#/ { sub(/^# ?/, ""); print; next } { exit }' "$1"
}

tf_help_if_asked() {
    # Print the usage of script $1 and exit when any later argument is -h or --help.
    local script=$1 arg
    shift
    for arg in "$@"; do
        case "$arg" in -h|--help) tf_usage "$script"; exit 0 ;; esac
    done
}

tf_activate() {
    # The venv, then ROS (system install if any) and the workspace overlay.
    set +u
    if [ -f /opt/ros/jazzy/setup.bash ]; then
        # shellcheck disable=SC1091
        source /opt/ros/jazzy/setup.bash
    fi
    # shellcheck disable=SC1091
    source "$TF_VENV/bin/activate"
    if [ -f "$TF_ROOT/install/setup.bash" ]; then
        # shellcheck disable=SC1091
        source "$TF_ROOT/install/setup.bash"
    fi
    set -u
    # Keep DDS discovery on this host unless the caller chose otherwise.
    export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
    export PYTHONUNBUFFERED=1
}

tf_ensure_setup() {
    # Set up first if needed (quick when nothing changed).
    "$TF_ROOT/scripts/setup.sh" --quiet
}

tf_exe() {
    # Path of an installed executable, exactly what `ros2 run tether_formation NAME` runs.
    echo "$TF_ROOT/install/tether_formation/lib/tether_formation/$1"
}

tf_random_domain() {
    # A domain id in 10..99 so concurrent runs on one host do not see each other.
    echo $(( (RANDOM % 90) + 10 ))
}
