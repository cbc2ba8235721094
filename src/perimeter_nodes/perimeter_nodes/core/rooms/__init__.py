"""Rooms and openings of a scanned floor: `find_rooms` (segmentation.py), the `RoomLayout` it returns
(layout.py) and its scores against a ground truth (evaluation.py)."""
