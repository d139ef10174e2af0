"""Figures and reports of plans and flights (ROS-free; matplotlib, no screen needed)."""
