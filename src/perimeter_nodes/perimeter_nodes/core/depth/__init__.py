"""depth stage of the ROS-free core."""
