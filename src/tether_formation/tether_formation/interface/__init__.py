"""ROS-free names and formats of the interfaces: topic names, stamps, parameter files."""
