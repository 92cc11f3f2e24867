"""A lean chunked MCAP writer for the recording hot path.

The records are those of the MCAP specification, serialized by the ``mcap`` package's
record classes, except message records, which are packed with one ``struct`` call into
the open chunk: the mcap package's ``Writer.add_message`` costs about 8 us per message in
Python (a dataclass, a record builder and an index entry), which is a third of the
recorder's budget at 20 kHz; this path costs about 1 us.

Layout written (as the mcap package's Writer with chunking, statistics, summary offsets
and CRCs): magic, Header, chunks (each followed by its MessageIndex records; a schema or
channel goes into the chunk that holds the next messages, so a recovered chunk is
self-describing), Metadata records, DataEnd, then the summary: Schemas, Channels,
Statistics, ChunkIndexes, MetadataIndexes (only when there is metadata), SummaryOffsets,
Footer with the summary CRC, magic. No attachment index group is written. Every CRC
the format has is written: each chunk's uncompressed CRC, the data section CRC (in
DataEnd, over every byte before it) and the summary CRC (in the footer).
"""

from __future__ import annotations

import struct
import zlib

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from panto_ros.bag.framing import FOOTER_CRC_PREFIX, MAGIC, MESSAGE_HEADER, OP_MESSAGE

_MSG_BODY = MESSAGE_HEADER.size - 9  # message fields before the payload


def _record_bytes(record: McapRecord) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


class ChunkedMcapWriter:
    """Write an MCAP file to a stream with ``write`` and ``tell`` (see module doc)."""

    def __init__(self, stream, chunk_size: int = 1024 * 1024, compression: str = 'zstd'):
        self._stream = stream
        self._chunk_size = int(chunk_size)
        if compression == 'zstd':
            import zstandard
            self._compress = zstandard.ZstdCompressor().compress
        elif compression == 'lz4':
            import lz4.frame
            self._compress = lz4.frame.compress
        elif compression == '':
            self._compress = None
        else:
            raise ValueError(f'unknown MCAP chunk compression {compression!r}')
        self._compression = compression
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk = bytearray()
        self._index: dict[int, list[tuple[int, int]]] = {}
        self._chunk_messages = 0
        self._chunk_start = 0
        self._chunk_end = 0
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}
        self._message_count = 0
        self._start = 0
        self._end = 0
        self._chunk_count = 0
        self._metadata_count = 0
        self._crc = 0  # data section CRC: every byte written before DataEnd

    def _write(self, data: bytes) -> None:
        self._crc = zlib.crc32(data, self._crc)
        self._stream.write(data)

    def start(self, profile: str, library: str) -> None:
        """Write the magic and the Header record."""
        self._write(MAGIC + _record_bytes(Header(profile=profile, library=library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Add a schema; return its id (1, 2, ...)."""
        sid = len(self._schemas) + 1
        schema = Schema(id=sid, data=data, encoding=encoding, name=name)
        self._schemas[sid] = schema
        self._chunk += _record_bytes(schema)
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str]) -> int:
        """Add a channel; return its id (1, 2, ...)."""
        cid = len(self._channels) + 1
        channel = Channel(id=cid, topic=topic, message_encoding=message_encoding,
                          metadata=dict(metadata), schema_id=schema_id)
        self._channels[cid] = channel
        self._counts[cid] = 0
        self._chunk += _record_bytes(channel)
        return cid

    def add_message(self, channel_id: int, log_time: int, data: bytes,
                    publish_time: int) -> None:
        """Append a message record to the open chunk (closed when it exceeds chunk_size)."""
        chunk = self._chunk
        offset = len(chunk)
        chunk += MESSAGE_HEADER.pack(OP_MESSAGE, _MSG_BODY + len(data), channel_id, 0, log_time,
                                     publish_time)
        chunk += data
        entry = self._index.get(channel_id)
        if entry is None:
            entry = self._index[channel_id] = []
        entry.append((log_time, offset))
        if self._chunk_messages == 0:
            self._chunk_start = self._chunk_end = log_time
        elif log_time < self._chunk_start:
            self._chunk_start = log_time
        elif log_time > self._chunk_end:
            self._chunk_end = log_time
        self._chunk_messages += 1
        self._counts[channel_id] += 1
        if len(chunk) > self._chunk_size:
            self.finalize_chunk()

    def finalize_chunk(self) -> None:
        """Write the open chunk and its message indexes (nothing if it has no message)."""
        if self._chunk_messages == 0:
            return
        raw = bytes(self._chunk)
        data = self._compress(raw) if self._compress else raw
        chunk = Chunk(compression=self._compression, data=data,
                      message_start_time=self._chunk_start,
                      message_end_time=self._chunk_end,
                      uncompressed_crc=zlib.crc32(raw), uncompressed_size=len(raw))
        chunk_bytes = _record_bytes(chunk)
        start = self._stream.tell()
        index_start = start + len(chunk_bytes)
        offsets = {}
        parts = [chunk_bytes]
        pos = index_start
        for cid, records in self._index.items():
            rec = _record_bytes(MessageIndex(channel_id=cid, records=records))
            offsets[cid] = pos
            pos += len(rec)
            parts.append(rec)
        self._write(b''.join(parts))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._chunk_start, message_end_time=self._chunk_end,
            chunk_start_offset=start, chunk_length=len(chunk_bytes),
            message_index_offsets=offsets, message_index_length=pos - index_start,
            compression=self._compression, compressed_size=len(data),
            uncompressed_size=len(raw)))
        if self._message_count == 0:
            self._start, self._end = self._chunk_start, self._chunk_end
        else:
            self._start = min(self._start, self._chunk_start)
            self._end = max(self._end, self._chunk_end)
        self._message_count += self._chunk_messages
        self._chunk_count += 1
        self._chunk = bytearray()
        self._index = {}
        self._chunk_messages = 0

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a Metadata record (after closing the open chunk)."""
        self.finalize_chunk()
        offset = self._stream.tell()
        rec = _record_bytes(Metadata(name=name, metadata=dict(data)))
        self._write(rec)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(rec), name=name))
        self._metadata_count += 1

    def finish(self) -> None:
        """Close the open chunk and write DataEnd, the summary and the footer."""
        self.finalize_chunk()
        self._stream.write(_record_bytes(DataEnd(data_section_crc=self._crc)))
        summary_start = self._stream.tell()
        groups = [
            (Opcode.SCHEMA, list(self._schemas.values())),
            (Opcode.CHANNEL, list(self._channels.values())),
            (Opcode.STATISTICS, [Statistics(
                attachment_count=0, channel_count=len(self._channels),
                channel_message_counts=dict(self._counts), chunk_count=self._chunk_count,
                message_count=self._message_count, message_end_time=self._end,
                message_start_time=self._start, metadata_count=self._metadata_count,
                schema_count=len(self._schemas))]),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
        ]
        if self._metadata_indexes:
            groups.append((Opcode.METADATA_INDEX, self._metadata_indexes))
        summary = bytearray()
        offsets = []
        for opcode, records in groups:
            if not records:
                continue
            begin = len(summary)
            for rec in records:
                summary += _record_bytes(rec)
            offsets.append(SummaryOffset(group_opcode=opcode,
                                         group_start=summary_start + begin,
                                         group_length=len(summary) - begin))
        offset_start = summary_start + len(summary)
        for so in offsets:
            summary += _record_bytes(so)
        crc = zlib.crc32(summary)
        footer = _record_bytes(Footer(summary_start=summary_start,
                                      summary_offset_start=offset_start, summary_crc=0))
        crc = zlib.crc32(footer[:FOOTER_CRC_PREFIX], crc)
        footer = footer[:FOOTER_CRC_PREFIX] + struct.pack('<I', crc)
        self._stream.write(bytes(summary) + footer + MAGIC)
