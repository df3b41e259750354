"""Many messages into a rosbags MCAP writer at once: the records its `write` would append.

rosbags' `Writer.write` costs ~20 µs per message in Python (a record built field by field,
the connection looked up in a list); an offline run writes ~10⁵ messages. `append_rows`
builds the MCAP Message records of whole numpy chunks with a few array operations and hands
them to the storage's pending chunk, keeping exactly the bookkeeping `Writer.write` and
`McapWriter.write` keep (message index, chunk and bag time spans, counts) and closing a chunk
where they would (after the first message that takes it past 1 MiB); `close_chunk` writes a
chunk and its message index as `McapWriter.close_chunk` does, the index as one array. The file
is the same, byte for byte, as writing the messages one by one (test/bag/test_bag_writer.py
checks this for the pinned rosbags); any other storage or compression falls back to
`Writer.write`.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from io import BytesIO
from itertools import chain, pairwise

import numpy as np
import numpy.typing as npt
from rosbags.interfaces import Connection
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.storage_mcap import (
    McapWriter,
    PendingChunk,
    write_record,
    write_string,
    write_uint32,
    write_uint64,
)

from teleop_core.wire import Payloads

_MESSAGE_OPCODE = 0x05
_RECORD_HEAD = np.dtype([
    ("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
    ("log_time", "<u8"), ("publish_time", "<u8"),
])
"""MCAP Message record up to its data (31 bytes, packed); rosbags writes sequence 0."""
_HEAD = _RECORD_HEAD.itemsize
_LENGTH_AFTER_FIELD = _HEAD - 9
"""Record length field = bytes after it: channel, sequence, two times (22) + data."""
_CHUNK_LIMIT = 2**20
"""McapWriter closes its chunk after the message that takes it past this size."""
_CHUNK_OPCODE, _MESSAGE_INDEX_OPCODE = 0x06, 0x07


def append_rows(
    writer: Writer,
    conns: Sequence[Connection],
    log_time_ns: npt.NDArray[np.int64],
    columns: Sequence[Payloads],
) -> None:
    """Write row k of `columns` (message k of each, in column order) at `log_time_ns[k]`."""
    n, c = len(log_time_ns), len(columns)
    if n == 0 or c == 0:
        return
    storage = writer.storage
    if not isinstance(storage, McapWriter) or writer.compression_mode != CompressionMode.NONE:
        for k, t in enumerate(log_time_ns.tolist()):
            for conn, payloads in zip(conns, columns, strict=True):
                writer.write(conn, t, payloads.message(k))
        return
    buffer, starts, ends = _records(conns, log_time_ns, columns)
    times = np.repeat(log_time_ns, c)
    channels = np.tile(np.array([conn.id for conn in conns], dtype=np.int64), n)
    _into_chunks(storage, buffer, starts, ends, times, channels)
    _count(writer, storage, {conn.id: n for conn in conns}, log_time_ns)


def append_messages(
    writer: Writer,
    conns: Sequence[Connection],
    log_time_ns: npt.NDArray[np.int64],
    payloads: Sequence[bytes],
) -> None:
    """Write message k (`payloads[k]` on `conns[k]` at `log_time_ns[k]`) in order, as that
    many `Writer.write` calls would: the same records, chunks and index, built with a few
    array operations per batch (the composed recorder's path, `teleop_runtime.recording`)."""
    n = len(payloads)
    if n == 0:
        return
    storage = writer.storage
    if not isinstance(storage, McapWriter) or writer.compression_mode != CompressionMode.NONE:
        for conn, t, data in zip(conns, log_time_ns.tolist(), payloads, strict=True):
            writer.write(conn, t, data)
        return
    lengths = np.fromiter(map(len, payloads), dtype=np.int64, count=n)
    channels = np.fromiter((conn.id for conn in conns), dtype=np.int64, count=n)
    head = np.zeros(n, dtype=_RECORD_HEAD)
    head["opcode"] = _MESSAGE_OPCODE
    head["length"] = lengths + _LENGTH_AFTER_FIELD
    head["channel"] = channels
    head["log_time"] = head["publish_time"] = log_time_ns
    sizes = lengths + _HEAD
    ends = np.cumsum(sizes)
    starts = ends - sizes
    is_head = np.zeros(int(ends[-1]), dtype=bool)
    is_head[(starts[:, None] + np.arange(_HEAD)).reshape(-1)] = True
    buffer = np.empty(int(ends[-1]), dtype=np.uint8)
    buffer[is_head] = head.view(np.uint8)
    buffer[~is_head] = np.frombuffer(b"".join(payloads), dtype=np.uint8)
    _into_chunks(storage, buffer, starts, ends, log_time_ns, channels)
    ids, counts = np.unique(channels, return_counts=True)
    _count(writer, storage, dict(zip(ids.tolist(), counts.tolist(), strict=True)), log_time_ns)


def _count(writer: Writer, storage: McapWriter, per_channel: dict[int, int],
           log_time_ns: npt.NDArray[np.int64]) -> None:
    """The counts and time spans `Writer.write` and `McapWriter.write` keep, for messages
    appended to the chunks directly (`per_channel`: messages per channel id)."""
    for cid, count in per_channel.items():
        storage.channel_stats[cid] += count
        writer.counts[cid] += count
    first, last = int(log_time_ns.min()), int(log_time_ns.max())
    storage.message_start_time = min(first, storage.message_start_time)
    storage.message_end_time = max(last, storage.message_end_time)
    writer.min_timestamp = min(first, writer.min_timestamp)
    writer.max_timestamp = max(last, writer.max_timestamp)


def _records(
    conns: Sequence[Connection], log_time_ns: npt.NDArray[np.int64], columns: Sequence[Payloads]
) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """The Message records in row order, back to back, and each one's start and end."""
    n, c = len(log_time_ns), len(columns)
    lengths = np.stack([p.lengths for p in columns], axis=1)  # (n, c)
    sizes = (lengths + _HEAD).reshape(-1)
    ends = np.cumsum(sizes)
    starts = ends - sizes
    buffer = np.empty(int(ends[-1]), dtype=np.uint8)
    heads = []
    for j, conn in enumerate(conns):
        head = np.zeros(n, dtype=_RECORD_HEAD)
        head["opcode"] = _MESSAGE_OPCODE
        head["length"] = lengths[:, j] + _LENGTH_AFTER_FIELD
        head["channel"] = conn.id
        head["log_time"] = head["publish_time"] = log_time_ns
        heads.append(head.view(np.uint8).reshape(n, _HEAD))
    # Runs of rows whose messages have the same lengths are (rows, row size) blocks in which
    # every column is a strided slice; many short runs are scattered byte by byte instead.
    runs = np.flatnonzero((lengths[1:] != lengths[:-1]).any(axis=1)) + 1
    if len(runs) > max(16, n // 256):
        _scatter(buffer, starts, c, heads, columns, lengths)
        return buffer, starts, ends
    for a, b in pairwise([0, *runs.tolist(), n]):
        row_size = int((lengths[a] + _HEAD).sum())
        first = int(starts[a * c])
        block = buffer[first:first + (b - a) * row_size].reshape(b - a, row_size)
        col = 0
        for j, payloads in enumerate(columns):
            size = int(lengths[a, j])
            data = payloads.data[payloads.offsets[a]:payloads.offsets[b]]
            block[:, col:col + _HEAD] = heads[j][a:b]
            block[:, col + _HEAD:col + _HEAD + size] = data.reshape(b - a, size)
            col += _HEAD + size
    return buffer, starts, ends


def _scatter(
    buffer: npt.NDArray[np.uint8],
    starts: npt.NDArray[np.int64],
    c: int,
    heads: list[npt.NDArray[np.uint8]],
    columns: Sequence[Payloads],
    lengths: npt.NDArray[np.int64],
) -> None:
    """Write each record's head and data at its start, byte by byte (any lengths)."""
    for j, payloads in enumerate(columns):
        record_starts = starts[j::c]
        buffer[record_starts[:, None] + np.arange(_HEAD)] = heads[j]
        shift = np.repeat(record_starts + _HEAD - payloads.offsets[:-1], lengths[:, j])
        buffer[shift + np.arange(len(payloads.data))] = payloads.data


def _into_chunks(
    storage: McapWriter,
    buffer: npt.NDArray[np.uint8],
    starts: npt.NDArray[np.int64],
    ends: npt.NDArray[np.int64],
    times: npt.NDArray[np.int64],
    channels: npt.NDArray[np.int64],
) -> None:
    """Append the records to the pending chunk(s) as `McapWriter.write` would, one by one."""
    m = len(starts)
    i = 0
    while i < m:
        chunk = storage.chunk
        shift = chunk.bio.tell() - int(starts[i])  # record position in the chunk - in buffer
        # the first record after which the chunk is past the limit closes it (inclusive)
        crossing = max(int(np.searchsorted(ends, _CHUNK_LIMIT - shift, side="right")), i)
        stop = min(crossing + 1, m)
        chunk.bio.write(buffer[int(starts[i]):int(ends[stop - 1])].tobytes())
        part = slice(i, stop)
        ts = times[part]
        chunk.message_start_time = min(int(ts.min()), chunk.message_start_time)
        chunk.message_end_time = max(int(ts.max()), chunk.message_end_time)
        ids = channels[part]
        offsets = starts[part] + shift
        _, first = np.unique(ids, return_index=True)
        for cid in ids[np.sort(first)].tolist():  # message index order: first appearance
            mine = ids == cid
            chunk.msgs[cid].extend(zip(ts[mine].tolist(), offsets[mine].tolist(), strict=True))
        if crossing < m:
            close_chunk(storage)
        i = stop


def close_chunk(storage: McapWriter) -> None:
    """`McapWriter.close_chunk`: the pending chunk, its message index records (one per channel,
    in first-message order) and its chunk index entry; then a new pending chunk."""
    chunk = storage.chunk
    rec = BytesIO()
    write_uint64(rec, chunk.message_start_time)
    write_uint64(rec, chunk.message_end_time)
    write_uint64(rec, chunk.bio.tell())
    write_uint32(rec, 0)
    compressed = storage.compressor(chunk.bio.getvalue())
    write_string(rec, storage.compression)
    write_uint64(rec, len(compressed))
    rec.write(compressed)
    chunk_start = storage.bio.tell()
    write_record(storage.bio, _CHUNK_OPCODE, rec)
    chunk_end = storage.bio.tell()
    offsets: list[tuple[int, int]] = []
    for cid, msgs in chunk.msgs.items():
        offsets.append((cid, storage.bio.tell()))
        entries = np.fromiter(chain.from_iterable(msgs), dtype="<u8", count=2 * len(msgs))
        head = cid.to_bytes(2, "little") + (8 * len(entries)).to_bytes(4, "little")
        storage.bio.write(_MESSAGE_INDEX_OPCODE.to_bytes(1, "little"))
        storage.bio.write((len(head) + 8 * len(entries)).to_bytes(8, "little"))
        storage.bio.write(head)
        storage.bio.write(entries.tobytes())
    rec = BytesIO()
    write_uint64(rec, chunk.message_start_time)
    write_uint64(rec, chunk.message_end_time)
    write_uint64(rec, chunk_start)
    write_uint64(rec, chunk_end - chunk_start)
    write_uint32(rec, len(offsets) * 10)
    for cid, offset in offsets:
        rec.write(cid.to_bytes(2, "little"))
        write_uint64(rec, offset)
    write_uint64(rec, storage.bio.tell() - chunk_end)
    write_string(rec, storage.compression)
    write_uint64(rec, len(compressed))
    write_uint64(rec, chunk.bio.tell())
    storage.chunks.append(rec)
    storage.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))


def flush(writer: Writer) -> None:
    """Close the pending chunk of a rosbags MCAP writer (before `Writer.close`, which would
    close it field by field)."""
    storage = writer.storage
    if isinstance(storage, McapWriter) and storage.chunk.bio.tell():
        close_chunk(storage)
