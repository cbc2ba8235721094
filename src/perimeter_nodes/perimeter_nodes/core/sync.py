"""Header-stamp matching of several streams (image, pose, depth, labels ...), bounded in memory.

The first stream named is the driver: each driver item is emitted once every required stream has
an item within `tolerance_ns` of its stamp. A driver item is dropped, with a reason, when a
required stream has moved past it without a match, or when too many items are pending.

Memory is bounded by count and by bytes: partner items that no driver item can match any more
(older than every pending and every later driver stamp) are released as soon as that is known,
and beyond `max_bytes` of payloads (numpy arrays count their nbytes) the oldest items go first.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass
from typing import Any, Callable


@dataclass(frozen=True)
class Matched:
    """One driver item and its partners: `items[stream]` is the payload matched to `stamp_ns`."""

    stamp_ns: int
    items: dict


@dataclass(frozen=True)
class Dropped:
    stamp_ns: int
    reason: str


class StampMatcher:
    """Match streams by header stamp. `streams[0]` drives; all streams are required.

    tolerance_ns: largest |stamp difference| accepted; max_pending: driver items kept waiting;
    max_buffer: partner items kept per stream; max_bytes: payload bytes kept in all.
    """

    def __init__(self, streams: tuple[str, ...], tolerance_ns: int, max_pending: int = 30, max_buffer: int = 200,
                 max_bytes: int = 256 * 2**20):
        if len(streams) < 1:
            raise ValueError('StampMatcher needs at least one stream')
        self.streams = tuple(streams)
        self.tolerance_ns = int(tolerance_ns)
        self.max_pending = int(max_pending)
        self.max_buffer = int(max_buffer)
        self.max_bytes = int(max_bytes)
        self._stamps: dict[str, list[int]] = {s: [] for s in streams}
        self._payloads: dict[str, list[Any]] = {s: [] for s in streams}
        self._latest_driver_ns: int | None = None

    @property
    def nbytes(self) -> int:
        """Payload bytes held (numpy arrays; other payloads count 0)."""
        return sum(getattr(p, 'nbytes', 0) for payloads in self._payloads.values() for p in payloads)

    def add(self, stream: str, stamp_ns: int, payload: Any) -> tuple[list[Matched], list[Dropped]]:
        """Insert an item; returns the driver items completed and dropped by this insertion.

        A driver item with the same stamp as a pending one replaces it (duplicated stamp)."""
        if stream not in self._stamps:
            raise KeyError(f'unknown stream {stream!r}; known: {self.streams}')
        stamps, payloads = self._stamps[stream], self._payloads[stream]
        i = bisect.bisect_left(stamps, stamp_ns)
        if i < len(stamps) and stamps[i] == stamp_ns:
            payloads[i] = payload
        else:
            stamps.insert(i, stamp_ns)
            payloads.insert(i, payload)
        dropped: list[Dropped] = []
        driver = self.streams[0]
        if stream == driver:
            self._latest_driver_ns = stamp_ns if self._latest_driver_ns is None else max(self._latest_driver_ns,
                                                                                        stamp_ns)
        limit = self.max_pending if stream == driver else self.max_buffer
        while len(stamps) > limit:
            old = stamps.pop(0)
            payloads.pop(0)
            if stream == driver:
                dropped.append(Dropped(old, f'more than {limit} frames waiting for a match'))
        matched, late = self._match()
        self._release_unmatchable()
        dropped += self._bound_bytes()
        return matched, dropped + late

    def _release_unmatchable(self) -> None:
        """Drop partner items older than every pending driver stamp and the latest driver stamp
        (less the tolerance): no driver item to come can match them."""
        if self._latest_driver_ns is None:
            return
        oldest_needed = min([self._latest_driver_ns, *self._stamps[self.streams[0]][:1]]) - self.tolerance_ns
        for s in self.streams[1:]:
            k = bisect.bisect_left(self._stamps[s], oldest_needed)
            if k:
                del self._stamps[s][:k], self._payloads[s][:k]

    def _bound_bytes(self) -> list[Dropped]:
        """Beyond max_bytes, drop the oldest item of any stream (a driver item with a reason)."""
        dropped = []
        while self.nbytes > self.max_bytes:
            stream = min((s for s in self.streams if self._stamps[s]), key=lambda s: self._stamps[s][0])
            old = self._stamps[stream].pop(0)
            self._payloads[stream].pop(0)
            if stream == self.streams[0]:
                dropped.append(Dropped(old, f'more than {self.max_bytes / 2**20:.0f} MiB waiting for a match'))
        return dropped

    def _nearest(self, stream: str, stamp_ns: int) -> int | None:
        stamps = self._stamps[stream]
        i = bisect.bisect_left(stamps, stamp_ns)
        best = None
        for j in (i - 1, i):
            if 0 <= j < len(stamps) and abs(stamps[j] - stamp_ns) <= self.tolerance_ns:
                if best is None or abs(stamps[j] - stamp_ns) < abs(stamps[best] - stamp_ns):
                    best = j
        return best

    def _match(self) -> tuple[list[Matched], list[Dropped]]:
        driver = self.streams[0]
        matched, dropped, keep = [], [], []
        for stamp, payload in zip(self._stamps[driver], self._payloads[driver]):
            items, missing_for_good = {driver: payload}, None
            for s in self.streams[1:]:
                j = self._nearest(s, stamp)
                if j is not None:
                    items[s] = self._payloads[s][j]
                elif self._stamps[s] and self._stamps[s][-1] > stamp + self.tolerance_ns:
                    missing_for_good = s
                    break
                else:
                    break
            if missing_for_good is not None:
                dropped.append(Dropped(stamp, f'no {missing_for_good} within '
                                              f'{self.tolerance_ns / 1e6:.0f} ms of the frame stamp'))
            elif len(items) == len(self.streams):
                matched.append(Matched(stamp, items))
            else:
                keep.append((stamp, payload))
        self._stamps[driver] = [k[0] for k in keep]
        self._payloads[driver] = [k[1] for k in keep]
        return matched, dropped

    def drain(self, reason: str) -> list[Dropped]:
        """Drop every pending driver item (e.g. when a stream is known to have stopped)."""
        out = [Dropped(s, reason) for s in self._stamps[self.streams[0]]]
        self._stamps[self.streams[0]], self._payloads[self.streams[0]] = [], []
        return out

    def pending(self) -> int:
        return len(self._stamps[self.streams[0]])


class FrameGate:
    """Admission at the head of a pipeline whose stages run at their own pace.

    At most `window` admitted frames are in flight (admitted, end not yet reported). A frame that
    arrives while the window is full waits as the one candidate; a newer arrival replaces it, so
    when a slot frees the newest frame goes in and the ones in between are skipped whole (their
    depth, labels and fusion together), never half-processed downstream. The pipeline so runs at
    the rate of its slowest stage with at most `window` frames of lag. An admitted frame whose end
    does not come within `timeout_s` (a stage that died or lost it) frees its slot.

    window 0: every frame is admitted (no flow control)."""

    def __init__(self, window: int, timeout_s: float, clock: Callable[[], float]):
        if window < 0 or timeout_s <= 0:
            raise ValueError(f'FrameGate needs window >= 0 and timeout_s > 0, got {window}, {timeout_s}')
        self.window = int(window)
        self.timeout_s = float(timeout_s)
        self._clock = clock
        self._in_flight: dict[int, float] = {}     # stamp_ns -> admission time (s)
        self._candidate: tuple[int, Any] | None = None
        self.expired = 0                            # admitted frames whose end never came

    @property
    def in_flight(self) -> int:
        return len(self._in_flight)

    def offer(self, stamp_ns: int, item: Any) -> tuple[list[tuple[int, Any]], list[int]]:
        """A new frame: returns (admitted [(stamp_ns, item)], skipped stamps)."""
        skipped = []
        if self._candidate is not None:
            if self._candidate[0] > stamp_ns:       # an older frame arriving late: the candidate stays
                return [], [stamp_ns]
            skipped.append(self._candidate[0])
        self._candidate = (int(stamp_ns), item)
        return self._admit(), skipped

    def ended(self, stamp_ns: int) -> list[tuple[int, Any]]:
        """A frame's end (any final status); unknown stamps are ignored. Returns the frames admitted."""
        self._in_flight.pop(int(stamp_ns), None)
        return self._admit()

    def _admit(self) -> list[tuple[int, Any]]:
        now = self._clock()
        for stamp, t in list(self._in_flight.items()):
            if now - t > self.timeout_s:
                del self._in_flight[stamp]
                self.expired += 1
        if self._candidate is None or (self.window and len(self._in_flight) >= self.window):
            return []
        admitted, self._candidate = self._candidate, None
        if self.window:
            self._in_flight[admitted[0]] = now
        return [admitted]
