"""rosbag2-compatible bag writer: a folder with ``metadata.yaml`` and ``<folder>_0.mcap``.

The MCAP records are written by :mod:`panto_ros.bag.mcapwriter`. The layout follows
rosbag2 jazzy (metadata version 9, storage ``mcap``):
``rosbag2_storage/yaml.hpp`` for ``metadata.yaml``, ``rosbag2_storage_mcap/mcap_storage.cpp``
for the MCAP file: profile ``ros2``, one schema per type (encoding ``ros2msg``, the full
concatenated definition from :mod:`panto_ros.bag.msgdefs`), one channel per topic with
message encoding ``cdr`` and metadata ``offered_qos_profiles`` and ``topic_type_hash``, and a
``rosbag2`` metadata record holding the serialized bag metadata.

Crash safety: the MCAP data go to the file unbuffered, chunk by chunk. A chunk is closed
when it fills (``chunk_size``) or when it has been open for ``flush_interval_s``, and
``metadata.yaml`` is rewritten atomically at those moments (at most once per interval), so
a killed writer leaves every complete chunk readable (see :class:`BagReader` recovery).
"""

from __future__ import annotations

import os
from pathlib import Path
import shutil
import threading
import time
from typing import Any

import yaml

from panto_ros import __version__
from panto_ros.bag import msgdefs, qos
from panto_ros.bag.errors import BagError, BagWriteError
from panto_ros.bag.mcapwriter import ChunkedMcapWriter

METADATA_VERSION = 9
_COMPRESSION = {'zstd': 'zstd', 'lz4': 'lz4', 'none': '', '': '', None: ''}


class _RawFile:
    """A file the mcap Writer writes straight to the OS (it would buffer a RawIOBase)."""

    def __init__(self, path: Path):
        self._f = open(path, 'xb', buffering=0)  # noqa: SIM115 (closed in close())

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            n = self._f.write(view)
            view = view[n:]
        return len(data)

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        pass

    def fsync(self) -> None:
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()


def _is_bag_folder(folder: Path) -> bool:
    """Return True if ``folder`` is a bag (metadata.yaml or .mcap) with plain files only.

    Files beside the bag (e.g. the quality report ``panto run`` writes into the bag
    folder) go with it; a folder without a bag, or with sub-folders, is never replaced.
    """
    entries = list(folder.iterdir())
    if any(e.is_dir() and not e.is_symlink() for e in entries):
        return False
    return any(e.name == 'metadata.yaml' or e.suffix == '.mcap' for e in entries)


class BagWriter:
    """Write a rosbag2 bag folder (MCAP storage) from serialized CDR messages.

    Parameters
    ----------
    folder : str or path-like
        The bag folder to create; it receives ``metadata.yaml`` and ``<name>_0.mcap``.
    overwrite : bool, default False
        Replace an existing non-empty folder; even then only a folder that holds nothing
        but a bag (plain files, a ``metadata.yaml`` or ``.mcap``) is replaced.
    compression : {'zstd', 'lz4', 'none', None}, default 'zstd'
        MCAP chunk compression.
    chunk_size : int, default 1 MiB
        Uncompressed bytes after which a chunk is closed.
    flush_interval_s : float, default 1.0
        Longest time a chunk stays open; ``metadata.yaml`` is rewritten at the same
        moments, so a killed writer leaves every closed chunk readable.

    Raises
    ------
    BagError
        The folder exists (without ``overwrite``), is not a bag, or cannot be created;
        or the compression is unknown.

    Notes
    -----
    Thread safe. Every CRC of the MCAP format is written (chunk, data section, summary).
    Use as a context manager, or call :meth:`close`, to write the summary and footer.

    Examples
    --------
    >>> with BagWriter('run1') as w:                                # doctest: +SKIP
    ...     w.add_topic('contact_force', 'geometry_msgs/msg/WrenchStamped')
    ...     w.write('contact_force', cdr_bytes, log_time_ns)
    """

    def __init__(self, folder: str | os.PathLike, overwrite: bool = False,
                 compression: str | None = 'zstd', chunk_size: int = 1024 * 1024,
                 flush_interval_s: float = 1.0):
        self.folder = Path(folder)
        if compression not in _COMPRESSION:
            raise BagError(f'unknown compression {compression!r}: use zstd, lz4 or none')
        name = self.folder.resolve().name
        if not name:
            raise BagError(f'{self.folder}: not a usable bag folder name')
        self._prepare_folder(overwrite)
        self.mcap_name = f'{name}_0.mcap'
        self.mcap_path = self.folder / self.mcap_name
        self._lock = threading.Lock()
        #: rosbag2 ``custom_data`` of metadata.yaml (str -> str): the recorder puts the
        #: run_id there, and ``write_error`` when the OS refused a write.
        self.custom_data: dict[str, str] = {}
        #: Why writing stopped (OSError text), None while all is well.
        self.failed: str | None = None
        try:
            self._file = _RawFile(self.mcap_path)
        except OSError as exc:
            raise BagWriteError(f'{self.mcap_path}: {exc.strerror or exc}') from exc
        self._writer = ChunkedMcapWriter(self._file, chunk_size=int(chunk_size),
                                         compression=_COMPRESSION[compression])
        try:
            self._writer.start(profile='ros2', library=f'panto_ros {__version__}')
        except OSError as exc:
            self._file.close()
            raise BagWriteError(f'{self.mcap_path}: {exc.strerror or exc}') from exc
        self._compression = compression or ''
        self._flush_interval = float(flush_interval_s)
        self._last_flush = time.monotonic()
        self._pending = 0
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, dict[str, Any]] = {}
        self._message_count = 0
        self._start_ns: int | None = None
        self._end_ns: int | None = None
        self._closed = False
        try:
            self._write_metadata()
        except OSError as exc:
            self._file.close()
            raise BagWriteError(f'{self.folder / "metadata.yaml"}: {exc.strerror or exc}'
                                ) from exc

    # ------------------------------------------------------------------ setup
    def _prepare_folder(self, overwrite: bool) -> None:
        folder = self.folder
        if folder.exists() and not folder.is_dir():
            raise BagError(f'{folder}: exists and is not a folder; cannot write a bag there')
        if folder.is_dir() and any(folder.iterdir()):
            if not overwrite:
                raise BagError(
                    f'{folder}: bag folder already exists; choose another name or pass '
                    f'overwrite=True (recorder parameter overwrite:=true) to replace it')
            if not _is_bag_folder(folder):
                raise BagError(
                    f'{folder}: refusing to overwrite: not a bag folder (no metadata.yaml or '
                    f'.mcap file) or it has sub-folders')
            shutil.rmtree(folder)
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BagWriteError(f'{folder}: cannot create bag folder: {exc}') from exc

    def add_topic(self, name: str, msg_type: str, offered_qos: Any = None,
                  type_hash: str | None = None, definition: str | None = None) -> None:
        """Register a topic before writing to it.

        Parameters
        ----------
        name : str
            Topic name, as recorded.
        msg_type : str
            Message type, ``pkg/msg/Type`` (or ``pkg/Type``).
        offered_qos : None, dict, rclpy QoSProfile or list of them, optional
            The publishers' offered QoS (see :func:`panto_ros.bag.qos.profile`).
        type_hash : str, optional
            The ``RIHS01_...`` type hash; looked up for installed types by default.
        definition : str, optional
            The ``ros2msg`` definition, instead of the one in ``share/<pkg>/msg``.

        Raises
        ------
        BagError
            The topic was added with another type, or the bag is closed.
        """
        msg_type = msgdefs.normalize_type(msg_type)
        profiles = qos.normalize(offered_qos)
        with self._lock:
            self._check_open()
            if name in self._topics:
                if self._topics[name]['type'] != msg_type:
                    raise BagError(
                        f'{self.mcap_path}: topic {name} already recorded as '
                        f'{self._topics[name]["type"]}, not {msg_type}')
                return
            if msg_type not in self._schemas:
                text = definition if definition is not None else msgdefs.full_definition(
                    msg_type)
                self._schemas[msg_type] = self._writer.register_schema(
                    name=msg_type, encoding='ros2msg', data=text.encode('utf-8'))
            thash = msgdefs.type_hash(msg_type) if type_hash is None else str(type_hash)
            channel = self._writer.register_channel(
                topic=name, message_encoding='cdr', schema_id=self._schemas[msg_type],
                metadata={'offered_qos_profiles': qos.dump(profiles),
                          'topic_type_hash': thash})
            self._topics[name] = {'type': msg_type, 'channel': channel, 'qos': profiles,
                                  'hash': thash, 'count': 0}

    # ------------------------------------------------------------------ writing
    def write(self, topic: str, cdr: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Append one serialized message.

        Parameters
        ----------
        topic : str
            A topic added with :meth:`add_topic`.
        cdr : bytes
            The CDR payload (with its 4-byte encapsulation header).
        log_time_ns : int
            When the recorder received it (ns).
        publish_time_ns : int, optional
            When it was published (ns); the log time by default.

        Raises
        ------
        BagError
            The topic was not added, or the bag is closed.
        """
        log_time_ns = int(log_time_ns)
        pub = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        with self._lock:
            info = self._topics.get(topic)
            if info is None:
                self._check_open()
                known = ', '.join(sorted(self._topics)) or 'none'
                raise BagError(f'{self.mcap_path}: topic {topic} was not added '
                               f'(add_topic first); topics: {known}')
            if self._closed:
                self._check_open()
            if self.failed:
                raise BagWriteError(self.failed)
            try:
                self._writer.add_message(channel_id=info['channel'], log_time=log_time_ns,
                                         data=cdr, publish_time=pub)
            except OSError as exc:
                raise self._failure(exc) from exc
            info['count'] += 1
            self._message_count += 1
            if self._start_ns is None or log_time_ns < self._start_ns:
                self._start_ns = log_time_ns
            if self._end_ns is None or log_time_ns > self._end_ns:
                self._end_ns = log_time_ns
            self._pending += 1
            now = time.monotonic()
            if now - self._last_flush >= self._flush_interval:
                self._flush_guarded(now)

    def flush(self) -> None:
        """Close the open chunk and rewrite metadata.yaml, so all data so far is durable."""
        with self._lock:
            self._check_open()
            if self.failed:
                raise BagWriteError(self.failed)
            self._flush_guarded(time.monotonic())

    def _flush_guarded(self, now: float) -> None:
        try:
            self._flush_locked(now)
        except OSError as exc:
            raise self._failure(exc) from exc

    def _failure(self, exc: OSError) -> BagWriteError:
        """Note the first write failure (in metadata.yaml too, if it can be written)."""
        if self.failed is None:
            size = self._file.tell() if not self._file._f.closed else 0
            self.failed = (f'{self.mcap_path}: {exc.strerror or exc} after '
                           f'{self._message_count} messages ({size} bytes)')
            self.custom_data['write_error'] = self.failed
            try:
                self._write_metadata()
            except OSError:
                pass
        return BagWriteError(self.failed)

    def _flush_locked(self, now: float) -> None:
        if self._pending:
            self._writer.finalize_chunk()
            self._pending = 0
            self._write_metadata()
        self._last_flush = now

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f'{self.mcap_path}: bag is closed')

    # ------------------------------------------------------------------ metadata
    @property
    def message_counts(self) -> dict[str, int]:
        """Messages written so far per topic."""
        with self._lock:
            return {name: info['count'] for name, info in self._topics.items()}

    def metadata(self) -> dict[str, Any]:
        """Return the bag metadata (the ``rosbag2_bagfile_information`` mapping)."""
        start = self._start_ns or 0
        duration = (self._end_ns - start) if self._end_ns is not None else 0
        topics = [{
            'topic_metadata': {
                'name': name,
                'type': info['type'],
                'serialization_format': 'cdr',
                'offered_qos_profiles': info['qos'],
                'type_description_hash': info['hash'],
            },
            'message_count': info['count'],
        } for name, info in self._topics.items()]
        return {
            'version': METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': self._message_count,
            'topics_with_message_count': topics,
            # rosbag2 "compression" is file/message compression; MCAP chunk compression
            # is a storage detail and is reported empty, as ros2 bag record does.
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.mcap_name],
            'files': [{
                'path': self.mcap_name,
                'starting_time': {'nanoseconds_since_epoch': start},
                'duration': {'nanoseconds': duration},
                'message_count': self._message_count,
            }],
            'custom_data': dict(self.custom_data) or None,
            'ros_distro': os.environ.get('ROS_DISTRO', 'jazzy'),
        }

    def _write_metadata(self) -> None:
        text = yaml.safe_dump({'rosbag2_bagfile_information': self.metadata()},
                              sort_keys=False, default_flow_style=False)
        tmp = self.folder / '.metadata.yaml.tmp'
        tmp.write_text(text, encoding='utf-8')
        os.replace(tmp, self.folder / 'metadata.yaml')

    # ------------------------------------------------------------------ closing
    def close(self) -> None:
        """Finish the MCAP file (summary, indexes, footer) and write metadata.yaml."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            if self.failed:
                # No summary after a refused write: the file ends after its last complete
                # chunk (or inside a partial one), which recovery reads as a crash.
                self._file.close()
                return
            error = None
            try:
                meta = yaml.safe_dump(self.metadata(), sort_keys=False,
                                      default_flow_style=False)
                self._writer.add_metadata('rosbag2', {'serialized_metadata': meta})
                self._writer.finish()
                self._file.fsync()
            except OSError as exc:
                error = self._failure(exc)
            finally:
                self._file.close()
                try:
                    self._write_metadata()
                except OSError as exc:
                    error = error or self._failure(exc)
            if error is not None:
                raise error

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
