"""Shared by the live tests (test_live.py, test_faults.py): small synthetic rooms and the
launched graph with a publisher/watcher beside it."""
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from perimeter_nodes.cli import main as cli
from perimeter_nodes.core.io.bag import BagReader
from perimeter_nodes.core.io.report import read_polygon_json
from perimeter_nodes.harness.live import LaunchedGraph, LiveSession
from perimeter_nodes.core.io.camera_stream import BagCamera, open_camera

FRAMES = 150  # 10 s at 15 Hz
RATE_HZ = 15.0


def small_room(directory: Path, kind: str, seed: int, frames: int = FRAMES) -> tuple[Path, np.ndarray]:
    """A 160x120 synthetic RGB-D bag and its ground-truth polygon."""
    bag = directory / f'{kind}_{seed}.mcap'
    assert cli(['synth', str(bag), '--kind', kind, '--seed', str(seed), '--frames', str(frames),
                '--width', '160', '--height', '120']) == 0
    return bag, read_polygon_json(directory / f'{kind}_{seed}.gt.json')


def bag_topics(bag: Path) -> tuple[BagCamera, list[str]]:
    camera = open_camera(BagReader(bag))
    return camera, camera.topics


@contextmanager
def launched(tmp_path: Path, topics: list[str], params_file: Path | None = None):
    """`perimeter launch` with the default parameters (best-effort camera subscriptions, as live)
    or `params_file`, and a LiveSession publishing `topics`, once every node is up."""
    with LaunchedGraph(params_file, tmp_path / 'launch.log') as graph, LiveSession(topics) as live:
        live.wait_for_graph(graph=graph)
        yield graph, live


def estimator_caught_up(live, timeout_s: float = 30.0) -> bool:
    """Wait until the estimator has answered a wall cloud holding the newest fused frame."""
    player = live.player

    def newest(node, statuses):
        stamps = [s for _, n, st, s in list(player.outputs.frame_events) if n == node and st in statuses]
        return max(stamps) if stamps else None

    def caught_up():
        fused = newest('tsdf_fuser', ('fused',))
        answered = newest('perimeter_estimator', ('published', 'unchanged', 'failed'))
        return fused is not None and answered is not None and answered >= fused
    return player.wait_until(caught_up, timeout_s)


def grid_problems(grid) -> list[str]:
    """What is wrong with an OccupancyGrid message (empty when it is valid)."""
    problems = []
    w, h = grid.info.width, grid.info.height
    cells = np.asarray(grid.data, dtype=np.int8)
    if grid.header.frame_id != 'map':
        problems.append(f"frame {grid.header.frame_id!r}, not 'map'")
    if w * h == 0 or cells.size != w * h:
        problems.append(f'{cells.size} cells for {w}x{h}')
    if not 0 < grid.info.resolution <= 1.0:
        problems.append(f'resolution {grid.info.resolution}')
    if not set(np.unique(cells).tolist()) <= {-1, 0, 100}:
        problems.append(f'cell values {sorted(set(np.unique(cells).tolist()))}')
    if not ((cells == 0).any() and (cells == 100).any()):
        problems.append('no free interior or no occupied walls')
    return problems
