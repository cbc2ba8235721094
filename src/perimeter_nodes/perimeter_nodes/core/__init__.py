"""ROS-free core of the perimeter pipeline. Nothing under this package imports rclpy."""
