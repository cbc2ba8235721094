"""synthetic stage of the ROS-free core."""
