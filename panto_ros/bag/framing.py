"""MCAP framing: magic, opcodes and the record layouts the reader, decoder and writer share.

From the MCAP specification (https://mcap.dev/spec): a file is the magic, records
``opcode (u8) | length (u64) | body``, and the magic again. Integers are little endian;
a string is ``u32 length | utf-8 bytes``. One module for these, so that
:mod:`.reader`, :mod:`.decode` and :mod:`.mcapwriter` do not import each other for them.
"""

from __future__ import annotations

import struct

try:  # ISA-L's CRC-32 is several times faster than zlib's, and gives the same values
    from isal.isal_zlib import crc32  # noqa: F401 (re-exported)
except ImportError:  # pragma: no cover (isal is optional)
    from zlib import crc32  # noqa: F401 (re-exported)

MAGIC = b'\x89MCAP0\r\n'

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_ATTACHMENT = 0x09
OP_ATTACHMENT_INDEX = 0x0A
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F
VALID_OPS = frozenset(range(0x01, 0x10))

U16 = struct.Struct('<H')
U32 = struct.Struct('<I')
U64 = struct.Struct('<Q')
#: Record prefix: opcode, body length.
RECORD = struct.Struct('<BQ')
RECORD_PREFIX = RECORD.size
#: Message body up to its payload: channel id, sequence, log time, publish time.
MESSAGE = struct.Struct('<HIQQ')
#: A whole message record header (prefix + message fields), as the writer packs it.
MESSAGE_HEADER = struct.Struct('<BQHIQQ')
#: Bytes from the start of a message record to its payload.
MSG_DATA_OFFSET = MESSAGE_HEADER.size
#: Footer record: prefix, summary start, summary offset start, summary CRC.
FOOTER = struct.Struct('<BQQQI')
#: Bytes of the footer record the summary CRC covers (all but the CRC itself).
FOOTER_CRC_PREFIX = FOOTER.size - 4
#: DataEnd record: prefix, data section CRC.
DATA_END = struct.Struct('<BQI')
#: Chunk body up to the compression string: start, end, uncompressed size, CRC.
CHUNK_FIXED = struct.Struct('<QQQI')


def read_string(buf: bytes, pos: int) -> tuple[str, int]:
    """Return the string at ``pos`` and the position after it (ValueError if cut)."""
    (n,) = U32.unpack_from(buf, pos)
    pos += 4
    if pos + n > len(buf):
        raise ValueError('string runs past the end of its record')
    return bytes(buf[pos:pos + n]).decode('utf-8'), pos + n


def read_str_map(buf: bytes, pos: int) -> tuple[dict[str, str], int]:
    """Return the ``map<string, string>`` at ``pos`` and the position after it."""
    (n,) = U32.unpack_from(buf, pos)
    end = pos + 4 + n
    pos += 4
    out = {}
    while pos < end:
        key, pos = read_string(buf, pos)
        value, pos = read_string(buf, pos)
        out[key] = value
    return out, end


def parse_chunk_header(body: bytes) -> tuple[int, int, int, int, str, int]:
    """Return (start, end, uncompressed size, uncompressed CRC, compression, records pos).

    ``body`` is a chunk record without its 9-byte prefix.
    """
    start, end, usize, crc = CHUNK_FIXED.unpack_from(body, 0)
    comp, pos = read_string(body, CHUNK_FIXED.size)
    (rlen,) = U64.unpack_from(body, pos)
    if pos + 8 + rlen > len(body):
        raise ValueError('chunk records length runs past the end of the chunk record')
    return start, end, usize, crc, comp, pos + 8
