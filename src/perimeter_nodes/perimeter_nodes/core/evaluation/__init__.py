"""evaluation stage of the ROS-free core."""
