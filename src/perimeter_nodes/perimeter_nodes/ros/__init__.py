"""Thin rclpy nodes: message conversion, parameters, QoS; all work is done by the core."""
