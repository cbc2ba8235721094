"""segmentation stage of the ROS-free core."""
