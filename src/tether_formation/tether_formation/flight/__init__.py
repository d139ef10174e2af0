"""Flying one run of the suite: the supervisor behind ``scripts/run_maneuver.sh``.

``python -m tether_formation.flight CONFIG [options] [name:=value ...]`` starts the nodes
of a run exactly as ``ros2 run`` would, with the parameter file and an overrides file it
writes, watches them, stops them in order and reports. See ``scripts/run_maneuver.sh
--help`` for the options.
"""
