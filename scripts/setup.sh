#!/usr/bin/env bash
# Set up from nothing: a venv with pinned dependencies, then the workspace built by colcon.
# Idempotent: each stage is skipped when its inputs have not changed since it last ran.
#   scripts/setup.sh [--quiet] [--force]
# Environment: TF_VENV (default .venv), PYTHON (default python3.11, else python3).
# Where /opt/ros/jazzy exists, that ROS is used and the ROS wheels are not installed.
set -euo pipefail
# shellcheck source=scripts/_env.sh
source "$(dirname "${BASH_SOURCE[0]}")/_env.sh"

quiet=0
force=0
for arg in "$@"; do
    case "$arg" in
        --quiet) quiet=1 ;;
        --force) force=1 ;;
        -h|--help) tf_usage "$0"; exit 0 ;;
        *) echo "setup.sh: unknown argument '$arg' (expected --quiet or --force)" >&2; exit 2 ;;
    esac
done
say() { [ "$quiet" = 1 ] || echo "[setup] $*"; }

cd "$TF_ROOT"
system_ros=0
[ -f /opt/ros/jazzy/setup.bash ] && system_ros=1

python=${PYTHON:-}
if [ -z "$python" ]; then
    python=$(command -v python3.11 || command -v python3 || true)
fi
if [ -z "$python" ]; then
    echo "setup.sh: no python3 found; install Python 3.11 (with venv) first" >&2
    exit 1
fi

# Stage 1: the venv and its packages.
req_files=(requirements.txt constraints.txt)
[ "$system_ros" = 1 ] || req_files+=(requirements-ros.txt)
# The interpreter's version is asked of the venv's own, a real binary: a version manager's
# shim (pyenv) costs a tenth of a second, and every script runs this check.
venv_python="$TF_VENV/bin/python"
[ -x "$venv_python" ] || venv_python=$python
req_hash=$( (cat "${req_files[@]}"; echo "system_ros=$system_ros"; "$venv_python" -V) \
    | sha256sum | cut -c1-16)
stamp="$TF_VENV/.tf_requirements"
if [ "$force" = 1 ] || [ ! -x "$TF_VENV/bin/python" ] || [ "$(cat "$stamp" 2>/dev/null)" != "$req_hash" ]; then
    venv_args=()
    if [ "$system_ros" = 1 ]; then
        say "using the ROS 2 install in /opt/ros/jazzy"
        set +u
        # shellcheck disable=SC1091
        source /opt/ros/jazzy/setup.bash
        set -u
        venv_args+=(--system-site-packages)
    fi
    if [ ! -x "$TF_VENV/bin/python" ]; then
        say "creating the venv $TF_VENV with $("$python" -V)"
        "$python" -m venv "${venv_args[@]}" "$TF_VENV"
    fi
    pip_args=(--disable-pip-version-check -c constraints.txt -r requirements.txt)
    [ "$system_ros" = 1 ] || pip_args+=(-r requirements-ros.txt)
    say "installing pinned dependencies (a few minutes the first time)"
    if [ "$quiet" = 1 ]; then
        "$TF_VENV/bin/python" -m pip install -q "${pip_args[@]}" >/dev/null
    else
        "$TF_VENV/bin/python" -m pip install "${pip_args[@]}"
    fi
    echo "$req_hash" > "$stamp"
else
    say "dependencies up to date"
fi

# Stage 2: the colcon build (-L: src/tether_formation/config links to config/).
src_hash=$( (find -L src colcon.meta -type f -not -name '*.pyc' -not -path '*/__pycache__/*' \
    -print0 | sort -z | xargs -0 sha256sum; cat "$stamp") | sha256sum | cut -c1-16)
build_stamp="$TF_ROOT/install/.tf_source"
if [ "$force" = 1 ] || [ ! -f "$build_stamp" ] || [ "$(cat "$build_stamp")" != "$src_hash" ]; then
    say "building the workspace with colcon"
    (
        set +u
        [ "$system_ros" = 1 ] && source /opt/ros/jazzy/setup.bash
        # shellcheck disable=SC1091
        source "$TF_VENV/bin/activate"
        set -u
        log=$(mktemp)
        if ! colcon build --base-paths src >"$log" 2>&1; then
            cat "$log" >&2
            echo "setup.sh: colcon build failed" >&2
            exit 1
        fi
        [ "$quiet" = 1 ] || cat "$log"
        rm -f "$log"
    )
    # The generated C that first flights would compile mid-flight (a disk cache).
    say "compiling ahead what the first flights need"
    PYTHONPATH="$TF_ROOT/src/tether_formation" "$TF_VENV/bin/python" \
        -m tether_formation.tools.warm_cache config >/dev/null
    echo "$src_hash" > "$build_stamp"
else
    say "workspace up to date"
fi
say "ready: source scripts/_env.sh && tf_activate, or use scripts/demo.sh and scripts/test.sh"
