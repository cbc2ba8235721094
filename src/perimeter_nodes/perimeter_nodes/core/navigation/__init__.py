"""Outputs for navigation: the perimeter as an occupancy grid."""
