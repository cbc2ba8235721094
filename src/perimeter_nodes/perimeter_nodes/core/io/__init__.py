"""io stage of the ROS-free core."""
