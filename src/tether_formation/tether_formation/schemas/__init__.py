"""Every executable's parameter schema, as data (no ROS, no CasADi)."""
