"""perimeter stage of the ROS-free core."""
