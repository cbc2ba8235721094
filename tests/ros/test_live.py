"""Issue 7: a synthetic room streamed live at 15 Hz into `perimeter launch` (separate, supervised
processes, default best-effort camera QoS): polygon updates while the stream runs, the final
polygon within the accuracy bar, a valid occupancy grid, /diagnostics from every node, and a
stable polygon once the room has been seen."""
import time

import pytest
from live_support import (RATE_HZ, bag_topics, estimator_caught_up, grid_problems, launched, small_room)

from perimeter_nodes.core.evaluation.metrics import polygon_iou
from perimeter_nodes.harness.player import frame_period_ns, stream_frames
from perimeter_nodes.launch.supervisor import NODES

pytestmark = pytest.mark.ros


def test_live_stream_through_launch(tmp_path):
    bag, gt_n2 = small_room(tmp_path, 'L', 21)
    camera, topics = bag_topics(bag)
    with launched(tmp_path, topics) as (graph, live):
        player = live.player
        start = time.monotonic()
        n = stream_frames(player, camera.frames(), RATE_HZ)
        end = time.monotonic()
        # paced at 15 Hz, not sent as a burst; on 2 loaded cores the publisher may run late, never early
        assert n == 150 and 0.85 * n / RATE_HZ <= end - start <= 2.0 * n / RATE_HZ, end - start
        during = [t for t, _, _ in player.outputs.polygons if start < t <= end]
        assert len(during) >= 1, 'no polygon update arrived while the stream ran'
        assert estimator_caught_up(live)
        final = live.latest_polygon()
        assert polygon_iou(final, gt_n2) >= 0.85
        assert live.wait_for_diagnostics(NODES), sorted(player.outputs.diagnostics)
        grid = live.latest_grid()
        assert grid is not None and grid_problems(grid) == []

        # stability: the trajectory again, backwards, stamps after the first pass: the room is fully seen
        seen = time.monotonic()
        answered_before = sum(1 for e in player.outputs.frame_events if e[1] == 'perimeter_estimator')
        frames = list(camera.frames())[::-1]  # walking back: the camera moves on continuously
        period_ns = frame_period_ns(frames)
        stream_frames(player, frames, RATE_HZ, stamps_from_ns=player.last_stamp_ns + period_ns,
                      stamp_period_ns=period_ns)
        assert estimator_caught_up(live)
        answered = sum(1 for e in player.outputs.frame_events if e[1] == 'perimeter_estimator') - answered_before
        assert answered >= 5, 'the estimator answered too few wall clouds during the second pass'
        later = [final] + [p for t, _, p in player.outputs.polygons if t > seen]
        steps = [1.0 - polygon_iou(a, b) for a, b in zip(later, later[1:])]
        print(f'second pass: {answered} clouds answered, {len(later) - 1} polygon updates, '
              f'largest IoU change {max(steps, default=0.0):.4f}')
        assert max(steps, default=0.0) < 0.05
        assert polygon_iou(live.latest_polygon(), gt_n2) >= 0.85
        assert graph.restarts() == 0 and graph.proc.poll() is None  # nothing died, supervisor up


def test_stream_command_publishes_at_its_rate_and_needs_a_graph(tmp_path, ros_node, wait_for, capsys):
    from sensor_msgs.msg import Image

    from perimeter_nodes.cli import main as cli
    from perimeter_nodes.ros.qos import sensor_qos
    bag, _ = small_room(tmp_path, 'rectangle', 26, frames=60)
    got = []
    ros_node.create_subscription(Image, '/camera/image_raw', lambda raw: got.append(time.monotonic()),
                                 sensor_qos('best_effort', 100), raw=True)
    assert cli(['stream', str(bag), '--wait-s', '1']) == 2  # no graph listening
    assert 'no graph subscribed' in capsys.readouterr().err
    # Four passes (8 s): discovery of the test's subscription costs the first frames (62 of 120 were lost once).
    assert cli(['stream', str(bag), '--rate', '30', '--loop', '4', '--wait-s', '0']) == 0
    assert 'streamed 240 frames' in capsys.readouterr().out
    assert wait_for(lambda: len(got) >= 100, 10), len(got)
    rate = (len(got) - 1) / (got[-1] - got[0])
    assert 20 < rate < 40, rate
