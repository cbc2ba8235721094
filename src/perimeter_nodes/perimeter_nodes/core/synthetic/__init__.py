"""synthetic stage of the ROS-free core: posed rooms for training and testing every later stage.

rooms (floor plans) -> scene (ray-castable world: materials, mesh, furniture) -> trajectory (camera
paths) -> render (RGB, z-depth, labels, normals) -> sequence (lazy, seeded sequences); preview draws
a sequence to a PNG. clouds samples wall point clouds from floor plans directly.
"""
