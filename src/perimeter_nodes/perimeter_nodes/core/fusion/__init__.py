"""fusion stage of the ROS-free core."""
