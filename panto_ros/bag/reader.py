"""Streaming reader for rosbag2 bag folders and bare MCAP files, from any writer.

A closed file is read through its summary once the summary CRC matches; a file without a
usable summary or footer is scanned up to its last complete record, and a
:class:`BagRecoveryWarning` says how much was recovered. Every CRC the file carries is
checked; a damaged chunk is never read as data: it is skipped and recorded in
:attr:`BagReader.damage`. Messages stream one chunk at a time (:meth:`BagReader.iter_blocks`
hands :mod:`panto_ros.bag.decode` numpy arrays per chunk). How damage is found and
reported: docs/bags.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import heapq
import os
from pathlib import Path
import struct
from typing import Any, Callable, Iterable, Iterator
import warnings

import numpy as np
import yaml

from panto_ros.bag import decode
from panto_ros.bag import qos as qos_mod
from panto_ros.bag.errors import BagCorruptionWarning, BagError, BagRecoveryWarning, Damage
from panto_ros.bag.framing import (
    DATA_END,
    FOOTER,
    FOOTER_CRC_PREFIX,
    MAGIC,
    MESSAGE,
    MSG_DATA_OFFSET,
    OP_ATTACHMENT,
    OP_CHANNEL,
    OP_CHUNK,
    OP_DATA_END,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_SCHEMA,
    RECORD,
    U16,
    U32,
    U64,
    VALID_OPS,
    crc32,
    parse_chunk_header,
    read_str_map,
    read_string,
)

__all__ = ['BagReader', 'Block', 'Channel', 'McapFile', 'MSG_DATA_OFFSET', 'Schema']

_UNCLOSED = 'unclosed'  # no footer and no trailing magic: the writer was killed
_NO_MAP = 'no chunk map'  # a closed file whose summary has no chunk indexes
_CRC_PIECE = 8 * 1024 * 1024


@dataclass
class Schema:
    """An MCAP schema: a message type and its definition."""

    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class Channel:
    """An MCAP channel: one topic."""

    id: int
    topic: str
    schema_id: int
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class Block:
    """A run of records to parse as a unit: a chunk, or top-level records of an unchunked file.

    ``index`` is the file range of the MessageIndex records that follow a chunk, if any;
    ``number`` the chunk's position among the file's chunks.
    """

    offset: int
    length: int
    compression: str | None  # None: plain top-level records, not a chunk
    start_time: int
    end_time: int
    uncompressed_size: int = 0
    index: tuple[int, int] | None = None
    index_channels: dict[int, int] = field(default_factory=dict)
    number: int = 0


class ChunkCorrupt(BagError):
    """A chunk failed its CRC, decompression or header check (internal)."""


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == '':
        return bytes(data)
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size or 0)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(data)
    raise ChunkCorrupt(f'unsupported chunk compression {compression!r}')


def _inflate(data: bytes, compression: str, size: int, crc: int) -> bytes:
    """Decompress a chunk's records and check their size and CRC (ChunkCorrupt if not)."""
    try:
        out = _decompress(data, compression, size)
    except ChunkCorrupt:
        raise
    except Exception as exc:  # noqa: BLE001 (zstd/lz4 raise their own error types)
        raise ChunkCorrupt(f'{compression} decompression failed: {exc}') from None
    if len(out) != size:
        raise ChunkCorrupt(f'decompressed to {len(out)} bytes, the chunk says {size}')
    if crc:
        got = crc32(out)
        if got != crc:
            raise ChunkCorrupt(f'uncompressed CRC mismatch (stored {crc:#010x}, computed '
                               f'{got:#010x})')
    return out


def _attachment_crc_ok(body: bytes) -> bool:
    """Check an Attachment record body against its CRC (True if it carries none)."""
    pos = 16  # log time, create time
    _, pos = read_string(body, pos)  # name
    _, pos = read_string(body, pos)  # media type
    (n,) = U64.unpack_from(body, pos)
    pos += 8 + n
    (crc,) = U32.unpack_from(body, pos)
    return crc == 0 or crc32(body[:pos]) == crc


@dataclass
class _Walk:
    """What a scan of the data section has found so far (``McapFile._scan``)."""

    crc: int                  # running data section CRC
    pos: int = 8              # offset of the record being read
    good: int = 8             # end of the last complete record
    counts: dict[int, int] = field(default_factory=dict)
    loose: Block | None = None  # the block of the unchunked messages being read
    clean_end: bool = False
    number: int = 0           # chunk number
    bad: tuple[Damage, dict[int, int]] | None = None  # the last damaged chunk, its losses
    bad_chunks: list[tuple[Damage, dict[int, int]]] = field(default_factory=list)


class McapFile:
    """One MCAP file: its schemas, channels, message counts and blocks of records.

    Parameters
    ----------
    path : path-like
        The ``.mcap`` file.

    Attributes
    ----------
    damage : list of Damage
        Damaged regions found so far (at open, and as chunks are read).
    recovered : bool
        True if the file was read by scanning (no usable summary).
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.counts: dict[int, int] = {}
        self.blocks: list[Block] = []
        self.damage: list[Damage] = []
        self._bad: dict[int, Damage] = {}  # chunk offset -> its damage
        self._seen: set[tuple] = set()
        self.recovered = False
        self.profile = ''
        self.library = ''
        try:
            self.size = self.path.stat().st_size
            self._f = open(self.path, 'rb')  # noqa: SIM115 (closed in close())
        except OSError as exc:
            raise BagError(f'{self.path}: cannot open: {exc.strerror or exc}') from exc
        try:
            self._open()
        except BaseException:
            self._f.close()
            raise

    def close(self) -> None:
        """Close the file."""
        self._f.close()

    def read_at(self, offset: int, length: int) -> bytes:
        """Read ``length`` bytes at ``offset``."""
        self._f.seek(offset)
        data = self._f.read(length)
        if len(data) != length:
            raise BagError(f'{self.path}: unexpected end of file at byte {offset + len(data)}')
        return data

    def _add_damage(self, damage: Damage) -> Damage:
        key = (damage.region, damage.offset, damage.chunk)
        if key in self._seen:
            return damage
        self._seen.add(key)
        self.damage.append(damage)
        warnings.warn(str(damage), BagCorruptionWarning, stacklevel=3)
        return damage

    # -------------------------------------------------------------- opening
    def _open(self) -> None:
        if self.size == 0:
            raise BagError(f'{self.path}: empty file, not an MCAP bag')
        head = self._f.read(8)
        if head != MAGIC:
            raise BagError(f'{self.path}: not an MCAP file (bad magic bytes {head[:8]!r} in '
                           f'the file header)')
        rec = self._f.read(9)
        if len(rec) == 9 and rec[0] == OP_HEADER:
            (n,) = U64.unpack_from(rec, 1)
            if n < self.size:
                body = self._f.read(n)
                try:
                    self.profile, pos = read_string(body, 0)
                    self.library, _ = read_string(body, pos)
                except (ValueError, struct.error, UnicodeDecodeError):
                    pass  # a damaged header: the data section CRC reports it
        reason = self._open_summary()
        if reason is not None:
            self._scan(reason)

    def _open_summary(self) -> str | None:
        """Read the summary once its CRC matches; None, or why the file must be scanned."""
        s_start, reason = self._summary_start()
        if reason is not None:
            return reason
        from mcap.reader import SeekingReader
        try:
            self._f.seek(0)
            summary = SeekingReader(self._f, validate_crcs=False).get_summary()
        except Exception as exc:  # noqa: BLE001 (any parse failure means: scan the file)
            return f'summary:the summary does not parse ({exc})'
        if summary is None:
            return _NO_MAP
        for sid, s in summary.schemas.items():
            self.schemas[sid] = Schema(sid, s.name, s.encoding, bytes(s.data))
        for cid, c in summary.channels.items():
            self.channels[cid] = Channel(cid, c.topic, c.schema_id, c.message_encoding,
                                         dict(c.metadata))
        if not summary.chunk_indexes:
            # Unchunked (or unindexed) file, or one without messages: the summary has no
            # map of the data section, so walk it (keeping the summary's channels).
            return _NO_MAP
        if summary.statistics is not None:
            self.counts = {int(k): int(v) for k, v in
                           summary.statistics.channel_message_counts.items()}
        self._take_chunk_indexes(summary.chunk_indexes)
        self._check_data_section(s_start - DATA_END.size)
        self._check_attachments(summary.attachment_indexes)
        if summary.statistics is None:
            self._count_by_scanning()
        return None

    def _summary_start(self) -> tuple[int, str | None]:
        """Check the footer and the summary CRC: the summary's offset, or why to scan."""
        tail_len = FOOTER.size + len(MAGIC)
        if self.size < len(MAGIC) + tail_len:
            return 0, _UNCLOSED
        footer_pos = self.size - tail_len
        tail = self.read_at(footer_pos, tail_len)
        op, length, s_start, so_start, s_crc = FOOTER.unpack_from(tail, 0)
        magic_ok = tail[-8:] == MAGIC
        footer_ok = (op == OP_FOOTER and length == FOOTER.size - 9 and s_start <= footer_pos
                     and so_start <= footer_pos and (so_start == 0 or so_start >= s_start))
        if not magic_ok and not footer_ok:
            return 0, _UNCLOSED
        if not magic_ok:
            return 0, 'trailing magic:the magic bytes at the end of the file are wrong'
        if not footer_ok:
            return 0, 'footer:the footer record does not parse'
        if s_start == 0:
            return 0, _NO_MAP
        if s_start < len(MAGIC) + DATA_END.size:
            return 0, 'footer:the footer points at a summary before the data section'
        if s_crc:
            crc = crc32(self.read_at(s_start, footer_pos - s_start))
            crc = crc32(tail[:FOOTER_CRC_PREFIX], crc)
            if crc != s_crc:
                return 0, (f'summary:summary CRC mismatch (stored {s_crc:#010x}, computed '
                           f'{crc:#010x}; the summary, its offsets or the footer are damaged)')
        return s_start, None

    def _take_chunk_indexes(self, chunk_indexes) -> None:
        """Keep each indexed chunk as a block (with its message index, if any)."""
        for number, ci in enumerate(chunk_indexes):
            index = None
            if ci.message_index_length:
                index = (ci.chunk_start_offset + ci.chunk_length, ci.message_index_length)
            self.blocks.append(Block(
                offset=ci.chunk_start_offset, length=ci.chunk_length,
                compression=ci.compression, start_time=ci.message_start_time,
                end_time=ci.message_end_time, uncompressed_size=ci.uncompressed_size,
                index=index, index_channels=dict(ci.message_index_offsets), number=number))

    def _check_attachments(self, attachment_indexes) -> None:
        """Check each indexed attachment's CRC."""
        for ai in attachment_indexes:
            try:
                body = self.read_at(ai.offset + 9, ai.length - 9)
                ok = _attachment_crc_ok(body)
            except (BagError, ValueError, struct.error):
                ok = False
            if not ok:
                self._add_damage(Damage(str(self.path), 'attachment',
                                        f'attachment {ai.name!r}: CRC mismatch',
                                        offset=ai.offset))

    def _check_data_section(self, data_end: int) -> None:
        """Check the data section CRC stored in the DataEnd record (if the writer set it)."""
        op, length, stored = DATA_END.unpack(self.read_at(data_end, DATA_END.size))
        if op != OP_DATA_END or length != 4:
            self._add_damage(Damage(str(self.path), 'data section',
                                    'no DataEnd record before the summary', offset=data_end,
                                    lost=None))
            return
        if not stored:
            return
        crc = 0
        self._f.seek(0)
        left = data_end
        while left:
            piece = self._f.read(min(left, _CRC_PIECE))
            if not piece:
                break
            crc = crc32(piece, crc)
            left -= len(piece)
        if crc != stored:
            self._add_damage(Damage(
                str(self.path), 'data section',
                f'data section CRC mismatch (stored {stored:#010x}, computed {crc:#010x}): '
                f'bytes between the file header and the summary are damaged (each chunk '
                f'is also checked by its own CRC, each message index against its chunk)',
                offset=0))

    def _count_by_scanning(self) -> None:
        counts: dict[int, int] = {}
        for block in self.blocks:
            buf = self.read_block(block)
            if buf is None:
                continue
            for cid, _, _, _, _ in self._iter_records(buf):
                counts[cid] = counts.get(cid, 0) + 1
        self.counts = counts

    def _scan(self, reason: str) -> None:
        """Walk the data section up to the last complete record (no summary to trust)."""
        f = self._f
        f.seek(8)
        walk = _Walk(crc=crc32(MAGIC))
        while True:
            head = f.read(9)
            if len(head) < 9:
                break
            op, length = RECORD.unpack(head)
            if op not in VALID_OPS or walk.pos + 9 + length > self.size:
                break
            body = f.read(length)
            if len(body) < length:
                break
            if op == OP_DATA_END or op == OP_FOOTER:
                self._scan_end(walk, op, body, length)
                break
            walk.crc = crc32(body, crc32(head, walk.crc))
            self._scan_record(walk, op, body, length)
            walk.pos += 9 + length
            walk.good = walk.pos
        self.counts = walk.counts
        for dmg, lost in walk.bad_chunks:
            if lost:
                dmg.lost = {self._topic_name(cid): n for cid, n in lost.items()}
            self._add_damage(dmg)
        self._report_scan(reason, walk)

    def _scan_end(self, walk: '_Walk', op: int, body: bytes, length: int) -> None:
        """Take the DataEnd or footer record that ends a clean data section."""
        walk.clean_end = True
        walk.good = walk.pos + 9 + length
        if op == OP_DATA_END and length >= 4:
            (stored,) = U32.unpack_from(body, 0)
            if stored and stored != walk.crc:
                self._add_damage(Damage(
                    str(self.path), 'data section',
                    f'data section CRC mismatch (stored {stored:#010x}, computed '
                    f'{walk.crc:#010x}); chunks were checked by their own CRCs',
                    offset=0))

    def _scan_record(self, walk: '_Walk', op: int, body: bytes, length: int) -> None:
        """Take one record of the data section other than its end."""
        if op == OP_CHUNK:
            self._scan_chunk(walk, body, length)
        elif op == OP_MESSAGE_INDEX:
            if walk.bad is not None and length >= 6:
                cid, nbytes = struct.unpack_from('<HI', body, 0)
                walk.bad[1][cid] = walk.bad[1].get(cid, 0) + nbytes // 16
        elif op == OP_SCHEMA or op == OP_CHANNEL:
            try:
                self._register(op, body)
            except (ValueError, struct.error, UnicodeDecodeError):
                pass  # an unreadable definition: its messages cannot be decoded anyway
        elif op == OP_ATTACHMENT:
            try:
                ok = _attachment_crc_ok(body)
            except (ValueError, struct.error, UnicodeDecodeError):
                ok = False
            if not ok:
                self._add_damage(Damage(str(self.path), 'attachment', 'CRC mismatch',
                                        offset=walk.pos))
        elif op == OP_MESSAGE:
            self._scan_message(walk, body, length)

    def _scan_chunk(self, walk: '_Walk', body: bytes, length: int) -> None:
        """Count an intact chunk's messages and keep it as a block; note a damaged one."""
        pos, number = walk.pos, walk.number
        start = end = None
        try:
            start, end, usize, ucrc, comp, rpos = parse_chunk_header(body)
            inner = _inflate(body[rpos:], comp, usize, ucrc)
            block = Block(pos, 9 + length, comp, start, end, usize, number=number)
            found: dict[int, int] = {}
            for cid, _, _, _, _ in self._iter_records(inner, register=True):
                found[cid] = found.get(cid, 0) + 1
        except (ChunkCorrupt, ValueError, struct.error, UnicodeDecodeError) as exc:
            detail = str(exc) if isinstance(exc, ChunkCorrupt) else \
                f'chunk record header unreadable ({exc})'
            dmg = Damage(str(self.path), 'chunk', detail, chunk=number, offset=pos,
                         start_ns=start, end_ns=end, lost=None)
            walk.bad = (dmg, {})
            walk.bad_chunks.append(walk.bad)
            self._bad[pos] = dmg
        else:
            for cid, n in found.items():
                walk.counts[cid] = walk.counts.get(cid, 0) + n
            self.blocks.append(block)
            walk.bad = None
        walk.number += 1
        walk.loose = None

    def _scan_message(self, walk: '_Walk', body: bytes, length: int) -> None:
        """Count a message outside any chunk, in the block of its unchunked neighbours."""
        (cid,) = U16.unpack_from(body, 0)
        (t,) = U64.unpack_from(body, 6)
        walk.counts[cid] = walk.counts.get(cid, 0) + 1
        loose, pos = walk.loose, walk.pos
        if loose is None or loose.offset + loose.length != pos:
            loose = walk.loose = Block(pos, 0, None, t, t)
            self.blocks.append(loose)
        loose.length = pos + 9 + length - loose.offset
        loose.start_time = min(loose.start_time, t)
        loose.end_time = max(loose.end_time, t)

    def _report_scan(self, reason: str, walk: '_Walk') -> None:
        """Say what the scan recovered, and why the file had to be scanned."""
        n = sum(walk.counts.values())
        chunks = sum(1 for b in self.blocks if b.compression is not None)
        good = walk.good
        if reason == _UNCLOSED and not walk.clean_end:
            self.recovered = True
            warnings.warn(
                f'{self.path}: bag was not closed cleanly (no summary/footer); recovered '
                f'{n} messages in {chunks} complete chunks, the first {good} of '
                f'{self.size} bytes; {self.size - good} trailing bytes were ignored',
                BagRecoveryWarning, stacklevel=5)
            return
        if reason not in (_UNCLOSED, _NO_MAP):
            self.recovered = True
            region, detail = reason.split(':', 1)
            self._add_damage(Damage(
                str(self.path), region, f'{detail}; the data section was scanned instead '
                f'({n} messages in {chunks} intact chunks)', offset=self.size - FOOTER.size - 8
                if region != 'summary' else None))
        if not walk.clean_end:
            self.recovered = True
            self._add_damage(Damage(
                str(self.path), 'data section', f'records unreadable from byte {good}: '
                f'{self.size - good} bytes up to the end of the file were skipped',
                offset=good, lost=None))

    def _topic_name(self, cid: int) -> str:
        ch = self.channels.get(cid)
        return ch.topic if ch else f'channel {cid}'

    def _register(self, op: int, body: bytes) -> None:
        if op == OP_SCHEMA:
            (sid,) = U16.unpack_from(body, 0)
            name, pos = read_string(body, 2)
            enc, pos = read_string(body, pos)
            (n,) = U32.unpack_from(body, pos)
            self.schemas.setdefault(sid, Schema(sid, name, enc, bytes(body[pos + 4:pos + 4 + n])))
        else:
            cid, sid = struct.unpack_from('<HH', body, 0)
            topic, pos = read_string(body, 4)
            enc, pos = read_string(body, pos)
            meta, _ = read_str_map(body, pos)
            self.channels.setdefault(cid, Channel(cid, topic, sid, enc, meta))

    # -------------------------------------------------------------- records
    def _iter_records(self, buf: bytes, register: bool = False
                      ) -> Iterator[tuple[int, int, int, int, int]]:
        """Yield (channel id, log time, publish time, data start, data end) of messages."""
        pos = 0
        n = len(buf)
        unpack_rec = RECORD.unpack_from
        unpack_msg = MESSAGE.unpack_from
        while pos + 9 <= n:
            op, length = unpack_rec(buf, pos)
            end = pos + 9 + length
            if end > n:
                break
            if op == OP_MESSAGE:
                cid, _, log, pub = unpack_msg(buf, pos + 9)
                yield cid, log, pub, pos + MSG_DATA_OFFSET, end
            elif register and (op == OP_SCHEMA or op == OP_CHANNEL):
                self._register(op, buf[pos + 9:end])
            pos = end

    def block_data(self, block: Block) -> bytes:
        """Return the record bytes of a block (decompressed and CRC-checked for a chunk).

        Raises ChunkCorrupt (a BagError) when the chunk fails a check.
        """
        raw = self.read_at(block.offset, block.length)
        if block.compression is None:
            return raw
        try:
            if raw[0] != OP_CHUNK:
                raise ValueError(f'opcode {raw[0]:#04x} where the chunk index points')
            _, _, usize, crc, comp, rpos = parse_chunk_header(memoryview(raw)[9:])
        except (ValueError, struct.error, UnicodeDecodeError) as exc:
            raise ChunkCorrupt(f'chunk record header unreadable ({exc})') from None
        if comp != block.compression or (block.uncompressed_size
                                         and usize != block.uncompressed_size):
            raise ChunkCorrupt(f'chunk record header ({comp!r}, {usize} bytes) differs from '
                               f'the chunk index ({block.compression!r}, '
                               f'{block.uncompressed_size} bytes)')
        return _inflate(memoryview(raw)[9 + rpos:], comp, usize, crc)

    def read_block(self, block: Block) -> bytes | None:
        """Return :meth:`block_data`, or None for a damaged chunk (recorded in ``damage``)."""
        if block.offset in self._bad:
            return None
        try:
            return self.block_data(block)
        except ChunkCorrupt as exc:
            dmg = Damage(str(self.path), 'chunk', str(exc), chunk=block.number,
                         offset=block.offset, start_ns=block.start_time,
                         end_ns=block.end_time, lost=self._index_counts(block))
            self._bad[block.offset] = dmg
            self._add_damage(dmg)
            return None

    def _index_counts(self, block: Block) -> dict[str, int] | None:
        """Messages per topic of a chunk, from its MessageIndex records (None if unknown)."""
        if block.index is None or not block.index_channels:
            return None
        base, length = block.index
        try:
            raw = self.read_at(base, length)
            out = {}
            for cid, off in block.index_channels.items():
                p = off - base
                op, _ = RECORD.unpack_from(raw, p)
                if op != OP_MESSAGE_INDEX or U16.unpack_from(raw, p + 9)[0] != cid:
                    return None
                (nbytes,) = U32.unpack_from(raw, p + 11)
                out[self._topic_name(cid)] = nbytes // 16
            return out
        except (BagError, struct.error):
            return None

    def block_index(self, block: Block, buf: bytes, channel_ids: set[int]
                    ) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Return {channel: (log times, record offsets)} of the messages in one block.

        Uses the chunk's MessageIndex records (vectorised) when the file has them and they
        match the records they point at, else walks the records.
        """
        out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        if block.index is not None and block.index_channels:
            wanted = {c: off for c, off in block.index_channels.items() if c in channel_ids}
            if not wanted:
                return out
            try:
                out = self._indexed(block, buf, wanted)
            except (ValueError, struct.error, BagError) as exc:
                self._add_damage(Damage(
                    str(self.path), 'message index',
                    f'the message index of chunk {block.number} does not match its records '
                    f'({exc}); the records were walked instead', chunk=block.number,
                    offset=block.index[0]))
            else:
                return out
            out = {}
        lists: dict[int, tuple[list[int], list[int]]] = {}
        for cid, log, _, start, _ in self._iter_records(buf):
            if cid in channel_ids:
                entry = lists.setdefault(cid, ([], []))
                entry[0].append(log)
                entry[1].append(start - MSG_DATA_OFFSET)
        for cid, (times, offsets) in lists.items():
            out[cid] = (np.asarray(times, dtype=np.int64), np.asarray(offsets, dtype=np.int64))
        return out

    def _indexed(self, block: Block, buf: bytes, wanted: dict[int, int]
                 ) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Read and check the MessageIndex entries of ``wanted`` channels (ValueError)."""
        base, length = block.index
        raw = self.read_at(base, length)
        data = np.frombuffer(buf, dtype=np.uint8)
        out = {}
        for cid, off in wanted.items():
            p = off - base
            op, _ = RECORD.unpack_from(raw, p)
            (ch,) = U16.unpack_from(raw, p + 9)
            if op != OP_MESSAGE_INDEX or ch != cid:
                raise ValueError(f'no index record for channel {cid} at byte {off}')
            (nbytes,) = U32.unpack_from(raw, p + 11)
            pairs = np.frombuffer(raw, dtype='<u8', count=nbytes // 8, offset=p + 15)
            times = pairs[0::2].astype(np.int64)
            offsets = pairs[1::2].astype(np.int64)
            order = np.argsort(offsets, kind='stable')
            times, offsets = times[order], offsets[order]
            # The index is outside the chunk's CRC: check each entry points at a message
            # record of this channel with this log time before trusting it.
            if offsets.size:
                if offsets[0] < 0 or offsets[-1] + MSG_DATA_OFFSET > data.size:
                    raise ValueError('offsets outside the chunk')
                ok = data[offsets] == OP_MESSAGE
                ok &= (data[offsets + 9].astype(np.int64)
                       | (data[offsets + 10].astype(np.int64) << 8)) == cid
                logs = data[(offsets + 15)[:, None] + np.arange(8)].view('<u8').reshape(-1)
                ok &= logs.astype(np.int64) == times
                if not ok.all():
                    raise ValueError(f'{int(np.count_nonzero(~ok))} entries of channel {cid} '
                                     f'do not point at its messages')
            out[cid] = (times, offsets)
        return out


class BagReader:
    """Read a rosbag2 bag folder or a bare ``.mcap`` file (from panto_ros, ros2 bag, rosbags).

    Parameters
    ----------
    path : str or path-like
        A rosbag2 bag folder (``metadata.yaml`` and its ``.mcap`` files, or just
        ``.mcap`` files) or one ``.mcap`` file.

    Raises
    ------
    BagError
        The path is not a readable bag (no such file, not MCAP, unsupported storage or
        compression); the message names the file and the cause.

    Warns
    -----
    BagRecoveryWarning
        A file was not closed cleanly and was read up to its last complete record.
    BagCorruptionWarning
        A CRC or framing check failed (at open, or when a damaged chunk is reached);
        :attr:`damage` lists what was damaged and lost.

    Notes
    -----
    :meth:`topics` maps topic -> (type, count); :meth:`messages` streams
    ``(topic, type, log_time_ns, cdr_bytes)`` in log-time order; :meth:`arrays` (and the
    ``read_*`` functions of :mod:`panto_ros.bag.decode`) decode hot types into numpy
    arrays block by block. Damaged chunks are skipped by every method.

    Examples
    --------
    >>> with BagReader('run1') as bag:                       # doctest: +SKIP
    ...     force = bag.arrays('contact_force')['force'][:, 2]
    ...     lost = bag.messages_lost
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.metadata: dict[str, Any] | None = None
        self.files: list[McapFile] = []
        if self.path.is_dir():
            paths = self._folder_files()
        elif self.path.exists():
            paths = [self.path]
        else:
            raise BagError(f'{self.path}: no such bag (folder or .mcap file)')
        try:
            for p in paths:
                self.files.append(McapFile(p))
        except BaseException:
            self.close()
            raise
        self._build_topics()

    def _folder_files(self) -> list[Path]:
        meta_path = self.path / 'metadata.yaml'
        try:
            names = os.listdir(self.path)
        except OSError as exc:
            raise BagError(f'{self.path}: cannot read bag folder: {exc.strerror}') from exc
        if meta_path.is_file():
            try:
                doc = yaml.safe_load(meta_path.read_text(encoding='utf-8'))
                info = doc['rosbag2_bagfile_information']
                rel = [Path(p).name for p in info.get('relative_file_paths', [])]
                storage = info.get('storage_identifier', 'mcap')
            except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
                raise BagError(f'{meta_path}: not a rosbag2 metadata file: {exc}') from exc
            if storage != 'mcap':
                raise BagError(f'{meta_path}: storage {storage!r} is not supported '
                               f'(only mcap); convert the bag with ros2 bag convert')
            mode = str(info.get('compression_mode') or '').lower()
            if mode not in ('', 'none'):
                raise BagError(f'{meta_path}: rosbag2 {mode} compression is not supported '
                               f'(MCAP chunk compression is); convert the bag with '
                               f'ros2 bag convert')
            self.metadata = info
            paths = [self.path / r for r in rel if (self.path / r).is_file()]
            if paths:
                return paths
        paths = sorted(self.path / n for n in names if n.endswith('.mcap'))
        if not paths:
            raise BagError(f'{self.path}: no .mcap file in bag folder')
        return paths

    def _build_topics(self) -> None:
        self._topics: dict[str, dict[str, Any]] = {}
        for fi, f in enumerate(self.files):
            for cid, ch in f.channels.items():
                schema = f.schemas.get(ch.schema_id)
                typ = schema.name if schema else ''
                entry = self._topics.setdefault(ch.topic, {
                    'type': typ, 'count': 0, 'channels': [], 'schema': schema,
                    'qos': qos_mod.load(ch.metadata.get('offered_qos_profiles', ''))})
                entry['count'] += f.counts.get(cid, 0)
                entry['channels'].append((fi, cid))

    @property
    def damage(self) -> list[Damage]:
        """Damaged regions found so far (at open, and in the chunks read since)."""
        return [d for f in self.files for d in f.damage]

    @property
    def messages_lost(self) -> int | None:
        """Messages lost in damaged chunks found so far (None if a loss is of unknown size)."""
        total = 0
        for d in self.damage:
            if d.messages_lost is None:
                return None
            total += d.messages_lost
        return total

    def verify(self, progress: Callable[[int], None] | None = None) -> list[Damage]:
        """Read and check every chunk of the bag (no decoding); return :attr:`damage`.

        Parameters
        ----------
        progress : callable, optional
            Called with the number of bytes of each chunk checked.

        Returns
        -------
        list of Damage
            Every damaged region of the bag (empty for an intact bag).
        """
        for f in self.files:
            for block in f.blocks:
                if block.compression is not None:
                    f.read_block(block)
                if progress:
                    progress(block.length)
        return self.damage

    @property
    def recovered(self) -> bool:
        """True if some file was not closed cleanly and was read by recovery."""
        return any(f.recovered for f in self.files)

    def close(self) -> None:
        """Close the files."""
        for f in self.files:
            f.close()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -------------------------------------------------------------- topics
    def topics(self) -> dict[str, tuple[str, int]]:
        """Return the bag's topics.

        Returns
        -------
        dict of str to (str, int)
            ``{topic: (message type, message count)}``; counts from the file's statistics
            (they include messages of damaged chunks).
        """
        return {name: (t['type'], t['count']) for name, t in self._topics.items()}

    def topic_type(self, topic: str) -> str:
        """Return the message type of ``topic``; BagError listing the topics if absent."""
        return self._topic(topic)['type']

    def offered_qos(self, topic: str) -> list[dict[str, Any]]:
        """Return the QoS profiles the recorded publishers of ``topic`` offered."""
        return self._topic(topic)['qos']

    def schema(self, topic: str) -> Schema | None:
        """Return the MCAP schema of ``topic``."""
        return self._topic(topic)['schema']

    def _topic(self, topic: str) -> dict[str, Any]:
        try:
            return self._topics[topic]
        except KeyError:
            have = ', '.join(f'{n} ({t["type"]}, {t["count"]} msgs)'
                             for n, t in sorted(self._topics.items())) or 'none'
            raise BagError(f'{self.path}: no topic {topic!r}; the bag has: {have}') from None

    def _select(self, topics: Iterable[str] | str | None) -> dict[int, set[int]]:
        if isinstance(topics, str):
            topics = [topics]
        names = list(self._topics) if topics is None else list(topics)
        sel: dict[int, set[int]] = {}
        for name in names:
            for fi, cid in self._topic(name)['channels']:
                sel.setdefault(fi, set()).add(cid)
        return sel

    # -------------------------------------------------------------- streaming
    def iter_blocks(self, topics: Iterable[str] | str | None = None
                    ) -> Iterator[tuple[bytes, dict[str, tuple[np.ndarray, np.ndarray]]]]:
        """Yield the blocks (chunks) holding ``topics``, one at a time, in file order.

        Parameters
        ----------
        topics : str or iterable of str, optional
            Topics to index; all by default.

        Yields
        ------
        bytes, dict of str to (ndarray, ndarray)
            The block's (decompressed, CRC-checked) record bytes and ``{topic: (log
            times, record offsets)}`` of the topics' messages in it. Damaged chunks are
            skipped (see :attr:`damage`).

        Notes
        -----
        A message payload starts at ``offset + MSG_DATA_OFFSET`` and its record length is
        the little-endian uint64 at ``offset + 1``.
        """
        for fi, cids in self._select(topics).items():
            f = self.files[fi]
            for block in f.blocks:
                if block.index_channels and not cids.intersection(block.index_channels):
                    continue  # none of the topics in this chunk: no need to read it
                buf = f.read_block(block)
                if buf is None:
                    continue  # damaged: recorded in self.damage, never read as data
                index = f.block_index(block, buf, cids)
                if index:
                    yield buf, {f.channels[c].topic: v for c, v in index.items()}

    def messages(self, topics: Iterable[str] | str | None = None
                 ) -> Iterator[tuple[str, str, int, bytes]]:
        """Stream the messages in log-time order.

        Parameters
        ----------
        topics : str or iterable of str, optional
            Topics to read; all by default.

        Yields
        ------
        tuple of (str, str, int, bytes)
            ``(topic, type, log_time_ns, cdr bytes)``. Only blocks whose time ranges
            overlap are merged, so memory stays bounded by a few chunks.
        """
        for topic, typ, log, _, data in self.messages_with_publish_time(topics):
            yield topic, typ, log, data

    def messages_with_publish_time(self, topics: Iterable[str] | str | None = None
                                   ) -> Iterator[tuple[str, str, int, int, bytes]]:
        """Like :meth:`messages`, with the publish (sender) time after the log time."""
        sel = self._select(topics)
        streams = []
        for fi, cids in sel.items():
            for block in self.files[fi].blocks:
                streams.append((block.start_time, block.end_time, fi, block, cids))
        streams.sort(key=lambda s: (s[0], s[2], s[3].offset))
        group: list[tuple] = []
        group_end = None
        for s in streams:
            if group and s[0] > group_end:
                yield from self._merge(group)
                group = []
            group.append(s)
            group_end = s[1] if group_end is None or len(group) == 1 else max(group_end, s[1])
        if group:
            yield from self._merge(group)

    def _block_messages(self, fi: int, block: Block, cids: set[int]
                        ) -> list[tuple[int, int, str, str, bytes]]:
        f = self.files[fi]
        buf = f.read_block(block)
        if buf is None:
            return []
        out = []
        for cid, log, pub, start, end in f._iter_records(buf):
            if cid in cids:
                ch = f.channels.get(cid)
                if ch is None:
                    continue
                schema = f.schemas.get(ch.schema_id)
                out.append((log, pub, ch.topic, schema.name if schema else '',
                            bytes(buf[start:end])))
        out.sort(key=lambda m: m[0])
        return out

    def _merge(self, group: list[tuple]) -> Iterator[tuple[str, str, int, int, bytes]]:
        if len(group) == 1:
            _, _, fi, block, cids = group[0]
            for log, pub, topic, typ, data in self._block_messages(fi, block, cids):
                yield topic, typ, log, pub, data
            return
        lists = [self._block_messages(fi, b, c) for _, _, fi, b, c in group]
        for log, pub, topic, typ, data in heapq.merge(*lists, key=lambda m: m[0]):
            yield topic, typ, log, pub, data

    def first_message(self, topic: str) -> tuple[int, bytes] | None:
        """Return (log time ns, cdr bytes) of the first recorded message of ``topic``.

        Only the chunks up to the first one holding the topic are read (a latched topic
        is recorded at the start). None if the topic has no (intact) message.
        """
        for raw, index in self.iter_blocks([topic]):
            times, offsets = index[topic]
            if len(offsets) == 0:
                continue
            off = int(offsets[0])
            (length,) = U64.unpack_from(raw, off + 1)
            return int(times[0]), bytes(raw[off + MSG_DATA_OFFSET:off + 9 + length])
        return None

    # -------------------------------------------------------------- decoding
    def decoder(self, topic: str) -> Callable[[bytes], Any]:
        """Return a function cdr bytes -> message object for ``topic`` (mcap_ros2, generic).

        Parameters
        ----------
        topic : str
            A topic of the bag.

        Returns
        -------
        callable
            Decodes one CDR payload into an object with the message's fields.
        """
        schema = self.schema(topic)
        if schema is None:
            raise BagError(f'{self.path}: topic {topic} has no schema to decode with')
        return decode.generic_decoder(schema.name, schema.encoding, schema.data)

    def decoded_messages(self, topics: Iterable[str] | str | None = None
                         ) -> Iterator[tuple[str, int, Any]]:
        """Yield (topic, log_time_ns, decoded message) with the generic decoder."""
        decoders: dict[str, Any] = {}
        for topic, _, log, data in self.messages(topics):
            dec = decoders.get(topic)
            if dec is None:
                dec = decoders[topic] = self.decoder(topic)
            yield topic, log, dec(data)

    def arrays(self, topic: str) -> dict[str, Any]:
        """Decode a whole topic of a hot type into numpy arrays (fast, vectorised).

        Parameters
        ----------
        topic : str
            A WrenchStamped, Odometry or JointState topic.

        Returns
        -------
        dict of str to ndarray
            ``log_time`` and ``stamp`` (int64 ns) and the type's fields, in log-time order
            (see :mod:`panto_ros.bag.decode`).
        """
        return decode.read_topic(self, topic)
