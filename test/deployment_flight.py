"""The deployment of config/deploy.yaml flown by scripts/run_maneuver.sh, as tests fly it.

Four processes (planner, simulator, tension controller, recorder) fly the deployment at
2 rev/orbit in one orbit, then keep station for a twentieth of an orbit. The undisturbed
flight is the session fixture ``deployment`` (conftest.py), flown once per test process
for every test that compares a flight with it.
"""

from __future__ import annotations

import os
import subprocess

from process_helpers import CONFIG_DIR, isolated_env, ROOT

RUN = os.path.join(ROOT, 'scripts', 'run_maneuver.sh')
DEPLOY = os.path.join(CONFIG_DIR, 'deploy.yaml')
SETTLE_ORBITS = 0.05  # 284 s at 500 km


def fly_deployment(out: str, *args: str, timeout: float = 400.0) -> subprocess.CompletedProcess:
    """Fly the deployment into ``out`` with run_maneuver.sh arguments ``args``."""
    cmd = [RUN, DEPLOY, '--out', out, '--timeout', str(int(timeout) - 30), *args,
           f'simulator:settle_orbits:={SETTLE_ORBITS}']
    return subprocess.run(cmd, env=isolated_env(), capture_output=True, text=True, timeout=timeout)


def start_deployment(out: str, *args: str) -> tuple[subprocess.Popen, int, str]:
    """Start a deployment; returns the run, its ROS domain and the file of its output."""
    env = isolated_env()
    log = os.path.join(out, 'run_maneuver.out')
    with open(log, 'w', encoding='utf-8') as f:
        proc = subprocess.Popen([RUN, DEPLOY, '--out', out, *args], env=env, stdout=f,
                                stderr=subprocess.STDOUT, text=True)
    return proc, int(env['ROS_DOMAIN_ID']), log


def run_output(log: str) -> str:
    """Return the last 3000 characters a started run wrote."""
    with open(log, encoding='utf-8') as f:
        return f.read()[-3000:]


def assert_end_conditions(errors: dict[str, float]) -> None:
    """Check the deployment's end: lengths 1 L, spinning at 2 rev/orbit."""
    assert errors['length_1'] < 0.01 and errors['length_2'] < 0.01, errors
    assert errors['spin_rate_1'] < 0.02 * 2.0 and errors['spin_rate_2'] < 0.02 * 2.0, errors
