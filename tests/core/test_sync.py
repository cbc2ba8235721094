from perimeter_nodes.core.sync import FrameGate, StampMatcher

MS = 1_000_000


def test_matches_within_tolerance_in_any_arrival_order():
    m = StampMatcher(('image', 'pose'), tolerance_ns=10 * MS)
    assert m.add('image', 100 * MS, 'img100') == ([], [])
    matched, dropped = m.add('pose', 104 * MS, 'pose104')
    assert [(x.stamp_ns, x.items) for x in matched] == [(100 * MS, {'image': 'img100', 'pose': 'pose104'})]
    matched, _ = m.add('image', 103 * MS, 'img103')  # pose first, image later
    assert matched[0].items['pose'] == 'pose104'


def test_frame_without_pose_dropped_once_the_pose_stream_passed_it():
    m = StampMatcher(('image', 'pose'), tolerance_ns=10 * MS)
    m.add('image', 100 * MS, 'a')
    matched, dropped = m.add('pose', 200 * MS, 'p')
    assert matched == [] and [d.stamp_ns for d in dropped] == [100 * MS] and 'no pose' in dropped[0].reason
    assert m.pending() == 0


def test_nearest_partner_and_out_of_order_stamps():
    m = StampMatcher(('image', 'pose'), tolerance_ns=20 * MS)
    m.add('pose', 110 * MS, 'p110')
    m.add('pose', 95 * MS, 'p95')  # out of order
    matched, _ = m.add('image', 100 * MS, 'img')
    assert matched[0].items['pose'] == 'p95'


def test_bounded_pending_and_duplicate_stamps():
    m = StampMatcher(('image', 'pose'), tolerance_ns=MS, max_pending=3, max_buffer=4)
    for i in range(3):
        m.add('image', i * MS * 100, i)
    m.add('image', 0, 'replaced')  # duplicated stamp replaces, does not grow
    assert m.pending() == 3
    _, dropped = m.add('image', 900 * MS, 9)
    assert len(dropped) == 1 and m.pending() == 3
    for i in range(10):
        m.add('pose', 10_000 * MS + i, i)
    assert len(m._stamps['pose']) == 4


def test_partners_no_frame_can_match_are_released_and_bytes_are_bounded():
    import numpy as np
    from perimeter_nodes.core.sync import StampMatcher
    ms = 1_000_000
    depth_hw = np.zeros((720, 1280), np.float32)                  # 3.7 MB, a 1280x720 depth frame
    matcher = StampMatcher(('image', 'depth'), 20 * ms)
    for i in range(100):                                           # depth arrives, its images are late
        matcher.add('depth', i * 66 * ms, depth_hw.copy())
    matched, _ = matcher.add('image', 99 * 66 * ms, 'image 99')
    assert [m.stamp_ns for m in matched] == [99 * 66 * ms]
    assert matcher.nbytes <= depth_hw.nbytes                       # the 99 older depth frames released
    # with no image at all, the byte bound holds: 64 MiB, not 200 frames x 3.7 MB
    matcher = StampMatcher(('image', 'depth'), 20 * ms, max_bytes=64 * 2**20)
    for i in range(200):
        matcher.add('depth', i * 66 * ms, depth_hw.copy())
    assert matcher.nbytes <= 64 * 2**20
    matched, _ = matcher.add('image', 199 * 66 * ms, 'image 199')  # the newest still matches
    assert len(matched) == 1


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_gate_admits_a_window_then_the_newest_candidate_skipping_the_rest_whole():
    clock = _Clock()
    gate = FrameGate(window=2, timeout_s=1.0, clock=clock)
    assert gate.offer(1, 'a') == ([(1, 'a')], [])
    assert gate.offer(2, 'b') == ([(2, 'b')], [])
    assert gate.offer(3, 'c') == ([], [])           # the window is full: 3 waits
    assert gate.offer(4, 'd') == ([], [3])          # ... and a newer frame replaces it
    assert gate.offer(0, 'late') == ([], [0])       # an older straggler never replaces the candidate
    assert gate.ended(99) == []                     # an end of a frame never admitted changes nothing
    assert gate.ended(1) == [(4, 'd')]              # a slot frees: the newest frame goes in
    assert gate.in_flight == 2
    assert gate.ended(2) == [] and gate.ended(4) == [] and gate.in_flight == 0
    assert gate.offer(5, 'e') == ([(5, 'e')], [])


def test_gate_frees_the_slot_of_a_frame_whose_end_never_comes():
    clock = _Clock()
    gate = FrameGate(window=1, timeout_s=1.0, clock=clock)
    gate.offer(1, 'a')
    assert gate.offer(2, 'b') == ([], [])
    clock.t = 0.5
    assert gate.offer(3, 'c') == ([], [2])
    clock.t = 1.5                                   # frame 1's end was lost
    assert gate.offer(4, 'd') == ([(4, 'd')], [3])
    assert gate.expired == 1


def test_gate_window_zero_admits_everything():
    gate = FrameGate(window=0, timeout_s=1.0, clock=_Clock())
    assert [gate.offer(s, s)[0] for s in range(5)] == [[(s, s)] for s in range(5)]
    assert gate.in_flight == 0
