"""rosbag2 reading and writing with raw CDR payloads.

Reads a rosbag2 directory (metadata.yaml with MCAP or sqlite3 storage, via rosbags) or a bare
`.mcap` file (via mcap, streamed so that a truncated file yields what it holds). Writes a bare
`.mcap` file (ros2 profile, ros2msg schemas: opens in Foxglove and RViz) or a rosbag2 directory
with MCAP or sqlite3 storage.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Mapping

from ..errors import BagError
from . import messages


@dataclass(frozen=True)
class BagMessage:
    """One message: log time in nanoseconds and the serialized CDR payload."""

    topic: str
    msgtype: str
    log_time_ns: int
    raw: bytes


def _is_mcap_file(path: Path) -> bool:
    return path.is_file() and path.suffix == '.mcap'


class BagReader:
    """Iterate the messages of a bag in log-time order. `skipped` counts unreadable records (the
    messages of damaged MCAP chunks included); `damaged_chunks` counts those chunks.

    `type_counts` is topic -> {msgtype: messages}: a topic may have connections of several types.
    `topics` is topic -> (msgtype, messages) of its most common type."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.skipped = 0
        self.damaged_chunks = 0
        self.truncated = False
        if not self.path.exists():
            raise BagError(f'bag {self.path} does not exist')
        if self.path.is_file() and self.path.suffix == '.db3':
            self.path = self.path.parent
        if not (_is_mcap_file(self.path) or (self.path / 'metadata.yaml').is_file()):
            raise BagError(f'{self.path} is neither a bare .mcap file nor a rosbag2 directory with metadata.yaml')
        self.type_counts = self._scan_topics()
        self.topics = {t: max(counts.items(), key=lambda kv: kv[1]) for t, counts in self.type_counts.items()}

    def _scan_topics(self) -> dict[str, dict[str, int]]:
        """topic -> {msgtype: message count}."""
        counts: dict[str, Counter] = {}
        if _is_mcap_file(self.path):
            for msg in self._iter_mcap(count_only=True):
                counts.setdefault(msg.topic, Counter())[msg.msgtype] += 1
            self.skipped = 0
            return {t: dict(c) for t, c in counts.items()}
        from rosbags.rosbag2 import Reader
        try:
            with Reader(self.path) as reader:
                for c in reader.connections:
                    counts.setdefault(c.topic, Counter())[c.msgtype] += c.msgcount
        except Exception as err:
            raise BagError(f'cannot open rosbag2 {self.path}: {err}') from err
        return {t: dict(c) for t, c in counts.items()}

    def count(self, topic: str, msgtype: str | None = None) -> int:
        """Messages on `topic` (of `msgtype` only, when given)."""
        counts = self.type_counts.get(topic, {})
        return sum(counts.values()) if msgtype is None else counts.get(msgtype, 0)

    def _iter_mcap(self, topics: set | None = None, count_only: bool = False,
                   msgtypes: Mapping[str, str] | None = None) -> Iterator[BagMessage]:
        """Stream the file record by record. A chunk that fails its CRC or does not decompress is
        skipped: its messages (counted from the chunk's message indexes) are added to `skipped`."""
        from mcap.exceptions import McapError
        from mcap.records import Channel, Chunk, Message, MessageIndex, Schema
        from mcap.stream_reader import StreamReader, breakup_chunk
        try:
            stream = self.path.open('rb')
        except OSError as err:
            raise BagError(f'cannot read {self.path}: {err}') from err
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        self.damaged_chunks = 0
        after_bad_chunk = False

        def records():
            nonlocal after_bad_chunk
            for record in StreamReader(stream, emit_chunks=True).records:
                if isinstance(record, Chunk):
                    try:
                        inner = breakup_chunk(record, validate_crc=True)
                    except Exception:  # CRC mismatch, zstd/lz4 errors, cut records: the chunk is lost
                        self.damaged_chunks += 1
                        after_bad_chunk = True
                        continue
                    after_bad_chunk = False
                    yield from inner
                elif isinstance(record, MessageIndex):
                    if after_bad_chunk:
                        self.skipped += len(record.records)
                else:
                    yield record
        with stream:
            try:
                for record in records():
                    if isinstance(record, Schema):
                        schemas[record.id] = record
                    elif isinstance(record, Channel):
                        channels[record.id] = record
                    elif isinstance(record, Message):
                        channel = channels.get(record.channel_id)
                        schema = schemas.get(channel.schema_id) if channel is not None else None
                        if schema is None or channel.message_encoding != 'cdr':
                            self.skipped += 1
                            continue
                        if (topics is None or channel.topic in topics) and \
                                (msgtypes is None or msgtypes.get(channel.topic, schema.name) == schema.name):
                            yield BagMessage(channel.topic, schema.name, record.log_time,
                                             b'' if count_only else bytes(record.data))
            except (McapError, EOFError, ValueError, OSError) as err:
                if 'magic' in str(err).lower() and self.skipped == 0:
                    raise BagError(f'{self.path} is not an MCAP file ({err})') from err
                self.truncated = True
            except Exception as err:  # the mcap library raises plain struct errors on corrupt framing
                self.truncated = True
                if not count_only:
                    raise BagError(f'{self.path} is corrupt: {err}') from err

    def messages(self, topics: list[str] | None = None,
                 msgtypes: Mapping[str, str] | None = None) -> Iterator[BagMessage]:
        """The messages on `topics` (all when None); with msgtypes (topic -> msgtype), only those of
        that type on the topics it names (other connections on them are left out)."""
        wanted = set(topics) if topics else None
        if _is_mcap_file(self.path):
            yield from self._iter_mcap(wanted, msgtypes=msgtypes)
            return
        from rosbags.rosbag2 import Reader
        try:
            with Reader(self.path) as reader:
                conns = [c for c in reader.connections if (wanted is None or c.topic in wanted)
                         and (msgtypes is None or msgtypes.get(c.topic, c.msgtype) == c.msgtype)]
                for conn, stamp, raw in reader.messages(connections=conns):
                    yield BagMessage(conn.topic, conn.msgtype, int(stamp), bytes(raw))
        except Exception as err:
            raise BagError(f'cannot read rosbag2 {self.path}: {err}') from err

    def __enter__(self) -> 'BagReader':
        return self

    def __exit__(self, *exc) -> None:
        return None


class BagWriter:
    """Write raw CDR messages. `path` ending in `.mcap` gives a bare MCAP file; anything else a
    rosbag2 directory with `storage` 'mcap' or 'sqlite3'."""

    def __init__(self, path: str | Path, storage: str = 'mcap'):
        self.path = Path(path)
        if storage not in ('mcap', 'sqlite3'):
            raise BagError(f"unknown bag storage '{storage}': use mcap or sqlite3")
        if self.path.exists():
            raise BagError(f'{self.path} exists already: remove it or choose another path')
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._bare = self.path.suffix == '.mcap'
        if self._bare and storage != 'mcap':
            raise BagError('a path ending in .mcap is a bare MCAP file: use storage mcap, or a directory path')
        self._channels: dict[tuple[str, str], object] = {}     # (topic, msgtype) -> channel / connection
        if self._bare:
            from mcap.writer import CompressionType, Writer
            self._stream = self.path.open('wb')
            self._mcap = Writer(self._stream, compression=CompressionType.ZSTD)
            self._mcap.start(profile='ros2', library='perimeter')
            self._schemas: dict[str, int] = {}
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer
            plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
            self._rosbag = Writer(self.path, version=9, storage_plugin=plugin)
            self._rosbag.open()

    def write(self, topic: str, msgtype: str, log_time_ns: int, raw: bytes) -> None:
        if self._bare:
            if msgtype not in self._schemas:
                self._schemas[msgtype] = self._mcap.register_schema(msgtype, 'ros2msg', messages.msgdef(msgtype).encode())
            if (topic, msgtype) not in self._channels:
                self._channels[topic, msgtype] = self._mcap.register_channel(topic, 'cdr', self._schemas[msgtype])
            self._mcap.add_message(self._channels[topic, msgtype], int(log_time_ns), raw, int(log_time_ns))
        else:
            if (topic, msgtype) not in self._channels:
                self._channels[topic, msgtype] = self._rosbag.add_connection(topic, msgtype,
                                                                             typestore=messages.TYPESTORE)
            self._rosbag.write(self._channels[topic, msgtype], int(log_time_ns), raw)

    def write_msg(self, topic: str, log_time_ns: int, msg: object) -> None:
        """Serialize a rosbags message object and write it."""
        self.write(topic, msg.__msgtype__, log_time_ns, messages.serialize(msg))

    def close(self) -> None:
        if self._bare:
            self._mcap.finish()
            self._stream.close()
        else:
            self._rosbag.close()

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc) -> None:
        self.close()
