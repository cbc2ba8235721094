"""Rooms and openings of a scanned floor (docs/rooms.md): `find_rooms` (segmentation.py, with the
doors and windows of openings.py), the `RoomLayout` it returns (layout.py), stable room ids over
a stream (tracking.py) and the scores against a ground truth (evaluation.py)."""
