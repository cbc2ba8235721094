"""Issue 8: faults of the live stream and of bags. The upstream stream pausing and resuming, a
burst at 10x the normal rate, a bag with a damaged chunk and garbage messages, a short soak
(the long one is benchmarks/soak.py), and a node killed mid-stream that the supervisor restarts
from its autosaved state. The streams go back and forth along the trajectory
with stamps that go on, so that the camera never jumps (a jump is a relocalisation to tsdf_fuser)."""
import json
import os
import signal
import time

import numpy as np
import pytest
from live_support import (FRAMES, RATE_HZ, bag_topics, estimator_caught_up, launched, small_room)

from perimeter_nodes.cli import main as cli
from perimeter_nodes.core.evaluation.metrics import polygon_iou
from perimeter_nodes.core.io.bag import BagReader, BagWriter
from perimeter_nodes.core.io import messages
from perimeter_nodes.core.io.report import read_polygon_json
from perimeter_nodes.launch.params import load_params, write_params
from perimeter_nodes.harness.live import soak
from perimeter_nodes.harness.player import frame_period_ns, stream_frames
from perimeter_nodes.launch.supervisor import NODES

pytestmark = pytest.mark.ros
PAUSE_S = 20.0
AUTOSAVE_S = 1.0
RECOVERY_FRAMES = 30  # a restarted fuser fuses again, and the estimator answers, within 2 s of stream


@pytest.mark.parametrize('pause_s', [PAUSE_S, pytest.param(180.0, marks=pytest.mark.slow)])
def test_stream_pause_and_resume(tmp_path, pause_s):
    """The camera stops for pause_s (20 s in the default suite, 3 minutes with -m slow) and goes on."""
    bag, gt_n2 = small_room(tmp_path, 'T', 22)
    camera, topics = bag_topics(bag)
    frames = list(camera.frames())
    with launched(tmp_path, topics) as (graph, live):
        player = live.player
        stream_frames(player, frames[:50], RATE_HZ)  # a third of the trajectory, then the camera stops
        assert estimator_caught_up(live)
        paused = time.monotonic()
        before = live.latest_polygon()
        time.sleep(pause_s)
        assert graph.restarts() == 0
        # every node is alive and reporting through the pause
        assert all(player.outputs.diagnostics_at.get(n, 0) > paused + pause_s - 3 for n in NODES), \
            player.outputs.diagnostics_at
        stream_frames(player, frames[50:], RATE_HZ)
        assert estimator_caught_up(live)
        final = live.latest_polygon()
        assert final is not None and player.outputs.polygon_stamp_ns > frames[50].stamp_ns  # updated after resuming
        assert polygon_iou(final, gt_n2) >= 0.85
        if before is not None:
            print(f'IoU before the pause {polygon_iou(before, gt_n2):.3f}, after {polygon_iou(final, gt_n2):.3f}')
        assert graph.restarts() == 0


def test_burst_at_ten_times_the_rate(tmp_path):
    bag, gt_n2 = small_room(tmp_path, 'rectangle', 23)
    camera, topics = bag_topics(bag)
    frames = list(camera.frames())
    with launched(tmp_path, topics) as (graph, live):
        player = live.player
        rss, took = [], []
        period_ns = frame_period_ns(frames)
        for k in range(4):  # 4 x 150 frames at 150 Hz, back and forth along the trajectory
            start = time.monotonic()
            stream_frames(player, frames[::-1] if k % 2 else frames, 10 * RATE_HZ,
                          stamps_from_ns=player.last_stamp_ns + period_ns if k else None, stamp_period_ns=period_ns)
            took.append(time.monotonic() - start)
            estimator_caught_up(live)
            rss.append(graph.rss_mb())
        assert np.median(took) < 0.5 * FRAMES / RATE_HZ, took  # it did burst (well above 15 Hz)
        assert graph.restarts() == 0 and graph.proc.poll() is None
        published = player.frames_published
        fused = player.outputs.ack_counts[('tsdf_fuser', 'fused')]
        assert live.player.wait_until(lambda: all(n in player.outputs.diagnostics for n in NODES), 10)
        diag = player.outputs.diagnostics
        counted = {n: {k: int(v) for k, v in diag[n].items() if k.startswith('count_')} for n in NODES}
        dropped = sum(c.get('count_frame_unmatched', 0) for c in counted.values())
        print(f'burst: {published} frames published, {fused} fused, {dropped} drops counted; '
              f'seconds per pass {[round(t, 2) for t in took]}; counters {counted}')
        print('RSS MiB per pass:', [{n: round(v) for n, v in r.items()} for r in rss])
        assert fused < published and dropped > 0  # frames were dropped, and the drops are counted
        for node in NODES:  # no growth without bound: second pass to last within 100 MiB
            assert rss[-1][node] - rss[1][node] < 100, (node, rss)
        iou = polygon_iou(live.latest_polygon(), gt_n2)
        assert iou >= 0.85


def _damage(bag, out, tmp_path):
    """A copy of `bag` with one chunk in the middle overwritten by garbage and one image replaced
    by bytes that are not CDR."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader
    garbled = tmp_path / 'garbled.mcap'
    with BagWriter(garbled) as w:
        for i, msg in enumerate(BagReader(bag).messages()):
            bad = msg.topic == '/camera/image_raw' and i // 5 == 20
            w.write(msg.topic, msg.msgtype, msg.log_time_ns, b'\x00\x01\x00\x00garbage' if bad else msg.raw)
    data = bytearray(garbled.read_bytes())
    with garbled.open('rb') as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    middle = chunks[len(chunks) // 2].data
    pos = data.find(middle[:64])
    data[pos + 100:pos + 4100] = bytes(range(256)) * 15 + bytes(160)
    out.write_bytes(bytes(data))


def test_replay_skips_a_damaged_chunk_and_garbage_messages(tmp_path, capsys):
    bag, gt_n2 = small_room(tmp_path, 'rectangle', 24)
    damaged = tmp_path / 'damaged.mcap'
    _damage(bag, damaged, tmp_path)
    reader = BagReader(damaged)
    assert reader.damaged_chunks == 1 and reader.topics['/camera/image_raw'][1] < FRAMES
    out = tmp_path / 'out'
    assert cli(['replay', str(damaged), '--out', str(out), '--single-process', '--no-progress']) == 0
    printed = capsys.readouterr().out
    skipped = int(printed.split(' unreadable messages skipped')[0].rsplit(' ', 1)[-1])
    assert skipped >= 6, printed  # the garbage image and the damaged chunk's messages
    assert 'damaged chunk' in printed and 'skipping 1 undecodable /camera/image_raw message' in printed
    result = json.loads((out / 'perimeter.json').read_text())
    assert 100 < result['frames_in'] < FRAMES  # the frames of the damaged chunk are gone, the rest went through
    assert polygon_iou(np.asarray(result['polygon']), read_polygon_json(tmp_path / 'rectangle_24.gt.json')) >= 0.85
    # the estimator's per-wall and per-corner support (issue 7), one entry per edge and per vertex
    n = len(result['polygon'])
    assert len(result['walls']) == len(result['corners']) == n, result
    assert all(w['measured'] and w['n_points'] > 0 and w['observed_length_m'] > 0.5 for w in result['walls'])
    assert all(0 < w['last_update_ns'] <= result['stamp_ns'] for w in result['walls'] + result['corners'])
    assert all(c['measured'] and c['n_points'] > 0 for c in result['corners'])
    # the per-stage medians of every stage (issue 7); conversion is timed by each input node
    stages = {'conversion', 'depth', 'segmentation', 'fusion', 'culling', 'clustering', 'polygon'}
    assert stages <= set(result['timings_ms']), result['timings_ms']
    by_node = result['timings_ms_by_node']
    assert all('conversion' in by_node[n] for n in ('mvs_depth', 'wall_seg', 'tsdf_fuser')), by_node
    assert result['timings_ms']['conversion'] == max(by_node[n].get('conversion', 0) for n in by_node)


@pytest.mark.parametrize('seconds', [60.0, pytest.param(3600.0, marks=pytest.mark.slow)])
def test_soak_memory_and_accuracy(tmp_path, seconds):
    """The looped room at twice the live rate through `perimeter launch`: 1 minute in the default
    suite, the hour of the soak with -m slow (benchmarks/soak.py prints the same figures)."""
    bag, gt_n2 = small_room(tmp_path, 'U', 25)
    result = soak(bag, gt_n2, seconds=seconds, rate_hz=2 * RATE_HZ, samples=4 if seconds <= 60 else 7,
                  log_path=tmp_path / 'launch.log', log=print)
    start, middle, end = result.at(0.0), result.at(0.5), result.at(1.0)
    assert result.restarts == 0 and result.frames_published >= 3 * FRAMES
    for node in NODES:
        grew = end.rss_mb[node] - middle.rss_mb[node]
        assert grew < 100 or grew < 0.3 * middle.rss_mb[node], (node, middle.rss_mb, end.rss_mb)
    assert start.frames_fused > 0
    for point in (middle, end):     # the start sample comes before the first pass has seen the whole room
        assert point.iou >= 0.85, point


def _cloud_points(raw) -> int:
    return 0 if raw is None else len(messages.cloud_to_points(messages.deserialize(raw, messages.POINT_CLOUD2)))


def test_killed_fuser_is_restarted_and_continues_from_its_autosave(tmp_path):
    """tsdf_fuser SIGKILLed mid-stream under `perimeter launch` with state_dir, autosave and
    load_on_start from the params file: the supervisor restarts it, it comes back active with the
    autosaved keyframes and republishes their walls before any new frame, and the perimeter goes on."""
    bag, gt_n2 = small_room(tmp_path, 'L', 27)
    camera, topics = bag_topics(bag)
    frames = list(camera.frames())
    kill_at = 90  # of 150: most of the room is fused
    state = {'state_dir': str(tmp_path / 'state'), 'autosave_period_s': AUTOSAVE_S, 'load_on_start': True}
    params = write_params(load_params(), tmp_path / 'params.yaml',
                          overrides={'tsdf_fuser': state, 'perimeter_estimator': state})
    with launched(tmp_path, topics, params) as (graph, live):
        player, outputs = live.player, live.player.outputs
        stream_frames(player, frames[:kill_at], RATE_HZ)
        assert estimator_caught_up(live)
        settled = time.monotonic() + 2 * AUTOSAVE_S  # an autosave after the last fused frame
        assert player.wait_until(lambda: outputs.diagnostics_at.get('tsdf_fuser', 0) > settled + 1.0, 20)
        saved = outputs.diagnostics['tsdf_fuser']
        assert int(saved['count_autosaves']) >= 1 and (tmp_path / 'state' / 'tsdf_fuser.npz').is_file(), saved
        keyframes, cloud_before = int(saved['keyframes']), outputs.wall_points_raw
        assert keyframes > 10 and live.latest_polygon() is not None

        killed = time.monotonic()
        os.kill(graph.pids['tsdf_fuser'], signal.SIGKILL)
        assert player.wait_until(lambda: graph.starts['tsdf_fuser'] == 2, 30), ''.join(graph.lines)
        assert player.wait_until(lambda: sum('] tsdf_fuser active' in line for line in graph.lines) == 2, 90), \
            ''.join(list(graph.lines)[-30:])
        assert any(f'load_on_start: loaded {keyframes} keyframes' in line for line in graph.lines), \
            [line for line in graph.lines if 'load_on_start' in line]
        # before any new frame: the walls of the saved map, and the estimator's answer to them
        assert player.wait_until(lambda: outputs.wall_points_raw is not cloud_before, 20)
        assert _cloud_points(outputs.wall_points_raw) > 0.8 * _cloud_points(cloud_before)
        assert player.wait_until(lambda: any(t > killed and n == 'perimeter_estimator'
                                             for t, n, _, _ in list(outputs.frame_events)), 30)
        answers = [st for t, n, st, _ in list(outputs.frame_events) if t > killed and n == 'perimeter_estimator']
        assert set(answers) <= {'published', 'unchanged'}, answers  # neither cleared nor failed
        assert polygon_iou(live.latest_polygon(), gt_n2) >= 0.85
        up = time.monotonic()
        assert player.wait_until(lambda: outputs.diagnostics_at.get('tsdf_fuser', 0) > up + 0.5, 10)
        back = outputs.diagnostics['tsdf_fuser']
        assert back['lifecycle_state'] == 'active' and int(back['keyframes']) == keyframes, back

        stream_frames(player, frames[kill_at:], RATE_HZ)
        assert estimator_caught_up(live)
        resumed = {f.stamp_ns: i for i, f in enumerate(frames[kill_at:])}
        fused = [resumed[s] for _, n, st, s in list(outputs.frame_events) if n == 'tsdf_fuser' and st == 'fused'
                 and s in resumed]
        answered = [resumed[s] for _, n, st, s in list(outputs.frame_events)
                    if n == 'perimeter_estimator' and st in ('published', 'unchanged') and s in resumed]
        print(f'restart: {keyframes} keyframes reloaded; after resuming, first frame fused #{min(fused, default=-1)}, '
              f'first answered #{min(answered, default=-1)}, {len(fused)} fused of {len(resumed)}')
        assert fused and min(fused) < RECOVERY_FRAMES and answered and min(answered) < RECOVERY_FRAMES
        assert polygon_iou(live.latest_polygon(), gt_n2) >= 0.85
        assert graph.restarts() == 1 and graph.proc.poll() is None
