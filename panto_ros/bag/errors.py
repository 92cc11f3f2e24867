"""Errors, warnings and the damage records of the bag package."""

from __future__ import annotations

from dataclasses import dataclass, field


class BagError(Exception):
    """A bag cannot be written or read; the message names the file and the cause."""


class BagWriteError(BagError):
    """The operating system refused to write the bag (no such folder, disk full, EFBIG).

    What was written before stays readable (complete chunks; see BagReader recovery).
    ``exit_code`` is what the recorder exits with (``panto run`` exit 5).
    """

    exit_code = 5
    label = 'recorder: cannot write the bag'


class BagRecoveryWarning(UserWarning):
    """A bag was not closed cleanly and was read only up to its last complete record."""


class BagCorruptionWarning(BagRecoveryWarning):
    """A CRC or framing check failed: a region of the bag is damaged (see :class:`Damage`)."""


@dataclass
class Damage:
    """One damaged region of a bag file, found by a CRC, decompression or framing check.

    Parameters
    ----------
    file : str
        The MCAP file.
    region : str
        ``'chunk'``, ``'message index'``, ``'data section'``, ``'summary'``, ``'footer'``,
        ``'trailing magic'`` or ``'attachment'``.
    detail : str
        What failed (the check and the values it compared).
    chunk : int, optional
        Number of the chunk in the file (0-based, file order).
    offset : int, optional
        Byte offset of the damaged record in the file.
    start_ns, end_ns : int, optional
        Log-time range of the messages of a damaged chunk.
    lost : dict of str to int, optional
        Messages lost per topic; empty when nothing was lost, None when unknown.
    """

    file: str
    region: str
    detail: str
    chunk: int | None = None
    offset: int | None = None
    start_ns: int | None = None
    end_ns: int | None = None
    lost: dict[str, int] | None = field(default_factory=dict)

    @property
    def messages_lost(self) -> int | None:
        """Messages lost with this region (None: unknown)."""
        return None if self.lost is None else sum(self.lost.values())

    def __str__(self) -> str:
        where = self.region
        if self.chunk is not None:
            where += f' {self.chunk}'
        if self.offset is not None:
            where += f' at byte {self.offset}'
        text = f'{self.file}: {where} is damaged: {self.detail}'
        if self.start_ns is not None and self.end_ns is not None:
            text += f'; log time {self.start_ns * 1e-9:.6f} - {self.end_ns * 1e-9:.6f} s'
        n = self.messages_lost
        if n is None:
            text += '; an unknown number of messages lost'
        elif n:
            per = ', '.join(f'{t}: {c}' for t, c in sorted(self.lost.items()))
            text += f'; {n} messages lost ({per})'
        if self.region == 'chunk':
            text += '; the chunk was skipped'
        return text

    def as_dict(self) -> dict:
        """Return the JSON form."""
        return {'file': self.file, 'region': self.region, 'detail': self.detail,
                'chunk': self.chunk, 'offset': self.offset, 'start_ns': self.start_ns,
                'end_ns': self.end_ns, 'messages_lost': self.messages_lost,
                'lost_by_topic': None if self.lost is None else dict(self.lost)}
