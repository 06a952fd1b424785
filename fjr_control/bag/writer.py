"""A rosbag2 (version 9) writer that keeps the bag readable on disk at every instant, for a bounded loss on SIGKILL.

rosbags' own ``Writer`` keeps everything of a bag in one open storage file and
writes ``metadata.yaml`` only at close: sqlite3 commits once at the end, MCAP
writes its chunk index and footer at the end. A recorder killed with SIGKILL
would leave nothing readable. :class:`BagWriter` makes what it has written
durable whenever :meth:`BagWriter.sync` is called (the recorder does so every
``split_period`` seconds):

- **sqlite3**, one file per run as ``ros2 bag record`` writes it
  (``<bag>_0.db3``): the file is in WAL mode; a sync commits the open
  transaction, checkpoints the WAL into the database file and atomically
  rewrites ``metadata.yaml`` with the synced counts. Readers that open the
  file immutable (rosbags) see the database as of the last checkpoint, always
  a consistent one; sqlite itself (``ros2 bag``, :func:`recover_sqlite`) also
  replays the WAL up to the last commit. Only a kill in the middle of a
  checkpoint (milliseconds per sync) leaves the file behind its WAL, which
  :func:`recover_sqlite` (``fjr analyze`` calls it) completes.
- **MCAP**: its summary and footer exist only once a file is closed, so a sync
  closes the open file into the bag as ``<bag>_<index>.mcap`` and starts a new
  one (a file per sync, as before).

:meth:`BagWriter.split` closes the open file and starts the next one for
either storage (``ros2 bag record --max-bag-duration``; off by default). At
any instant the folder is a complete rosbag2 that ``ros2 bag info``,
``ros2 bag play`` and rosbags' AnyReader accept. No rclpy here.
"""

from __future__ import annotations

import os
import sqlite3
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Literal, Protocol

import yaml
from rosbags.interfaces import Connection, ConnectionExtRosbag2, MessageDefinition, MessageDefinitionFormat, Qos
from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from fjr_control.core.errors import FjrError

BAG_VERSION = 9
STORAGES = ("sqlite3", "mcap")
_EXTENSION = {"sqlite3": "db3", "mcap": "mcap"}


class BagWriteError(FjrError):
    """The bag cannot be created or written (existing path, unwritable folder, full disk)."""


class _Storage(Protocol):
    path: Path

    def add_msgtype(self, connection: Connection) -> None: ...

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None: ...

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None: ...

    def close(self, version: int, metadata: str) -> None: ...

    def abort(self) -> None: ...


class _SqliteFile:
    """One rosbag2 sqlite3 file (rosbags' schema) written in WAL mode with explicit commits."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.conn = sqlite3.connect(path, isolation_level=None)  # transactions are ours
        self.conn.execute("PRAGMA journal_mode=WAL")
        # The WAL survives a killed process whatever the setting; NORMAL only skips fsyncs a power loss needs.
        self.conn.execute("PRAGMA synchronous=NORMAL")
        self.conn.execute("PRAGMA wal_autocheckpoint=0")  # checkpoints are sync()'s, right after each commit
        self.conn.executescript(Sqlite3Writer.SQLITE_SCHEMA)
        self.conn.execute("BEGIN")

    def add_msgtype(self, connection: Connection) -> None:
        self.conn.execute(
            "INSERT INTO message_definitions (topic_type, encoding, encoded_message_definition, type_description_hash)"
            " VALUES(?, ?, ?, ?)",
            (
                connection.msgtype,
                "ros2msg" if connection.msgdef.format == MessageDefinitionFormat.MSG else "ros2idl",
                connection.msgdef.data,
                connection.digest,
            ),
        )

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        ext = connection.ext
        serialization = ext.serialization_format if isinstance(ext, ConnectionExtRosbag2) else "cdr"
        self.conn.execute(
            "INSERT INTO topics VALUES(?, ?, ?, ?, ?, ?)",
            (
                connection.id,
                connection.topic,
                connection.msgtype,
                serialization,
                offered_qos_profiles,
                connection.digest,
            ),
        )

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        insert = "INSERT INTO messages (topic_id, timestamp, data) VALUES(?, ?, ?)"
        self.conn.execute(insert, (connection.id, timestamp, data))

    def _reserve(self) -> None:
        """Reserve, before a commit, the space its checkpoint will need (the open transaction's page count).

        A disk that fills up fails here: the transaction is rolled back and everything committed is
        already checkpointed, so neither the checkpoint nor the one sqlite runs when the connection
        closes stops halfway (a file immutable readers find malformed). Readers ignore the zeros past
        the header's page count.
        """
        (pages,) = self.conn.execute("PRAGMA page_count").fetchone()
        (page_size,) = self.conn.execute("PRAGMA page_size").fetchone()
        if os.path.getsize(self.path) < pages * page_size:
            fd = os.open(self.path, os.O_RDWR)
            try:
                os.posix_fallocate(fd, 0, pages * page_size)
            finally:
                os.close(fd)

    def sync(self) -> None:
        """Commit, and checkpoint the WAL into the database file (what immutable readers read)."""
        self._reserve()
        self.conn.execute("COMMIT")
        busy, _, _ = self.conn.execute("PRAGMA wal_checkpoint(PASSIVE)").fetchone()
        if busy:  # no other connection writes this file: it cannot be, but never claim a sync that did not happen
            raise sqlite3.OperationalError(f"checkpoint of {self.path.name} did not complete")
        self.conn.execute("BEGIN")

    def close(self, version: int, metadata: str) -> None:
        self.conn.execute("INSERT INTO metadata(metadata_version, metadata) VALUES(?, ?)", (version, metadata))
        self._reserve()
        self.conn.execute("COMMIT")
        # Back to a rollback journal: the WAL is checkpointed and removed, one plain file as rosbag2 leaves it.
        self.conn.execute("PRAGMA journal_mode=DELETE")
        self.conn.close()

    def abort(self) -> None:
        try:
            self.conn.rollback()
        finally:
            self.conn.close()


def recover_sqlite(path: Path) -> bool:
    """Complete the interrupted checkpoint of a killed recorder's ``.db3`` file; True if there was one.

    A file left in WAL mode with its ``-wal`` beside it is opened once as sqlite opens any database:
    the WAL is replayed up to its last commit and checkpointed, and the file becomes a plain one.
    Changes the file in place, as ``ros2 bag reindex`` changes a bag.
    """
    wal = path.with_name(path.name + "-wal")
    if not wal.exists():
        return False
    conn = sqlite3.connect(path, isolation_level=None)
    try:
        conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        conn.execute("PRAGMA journal_mode=DELETE")
    finally:
        conn.close()
    return True


@dataclass
class _FileInfo:
    path: str
    start: int
    end: int
    count: int


def jazzy_typestore() -> Typestore:
    return get_typestore(Stores.ROS2_JAZZY)


def ros_type_name(msgtype: str) -> str:
    """``sensor_msgs/msg/JointState`` for rosbags' and rclpy's spellings of a type."""
    return msgtype if "/msg/" in msgtype else msgtype.replace("/", "/msg/", 1)


class BagWriter:
    """Write a rosbag2 folder whose metadata.yaml always describes what is durable on disk.

    A context manager: ``with BagWriter(path) as bag:`` opens the bag (:meth:`open`) and closes it
    (:meth:`close`) at the end of the block, also when the block raises::

        with BagWriter(path, storage="mcap") as bag:
            connection = bag.add_topic("joint_states", "sensor_msgs/msg/JointState")
            bag.write(connection, stamp_ns, raw)

    Every error is a :class:`BagWriteError` (an FjrError), chained from the OSError or
    sqlite3.Error behind it. After a write error the writer has aborted: what was not synced is
    lost, the synced part and its metadata.yaml stay a valid bag, and the writer is closed.
    """

    def __init__(
        self,
        path: Path | str,
        *,
        storage: str = "sqlite3",
        typestore: Typestore | None = None,
        custom_data: Mapping[str, str] | None = None,
    ) -> None:
        """A writer of the bag folder ``path`` (not created before :meth:`open`).

        ``custom_data``: rosbag2's string map of metadata.yaml (the recorder's joint names).

        Raises:
            BagWriteError: ``storage`` is neither ``sqlite3`` nor ``mcap``.

        """
        if storage not in STORAGES:
            raise BagWriteError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")
        self.path = Path(path)
        self.storage_id = storage
        self.custom_data = dict(custom_data) if custom_data else None
        self.typestore = typestore or jazzy_typestore()
        self.connections: list[Connection] = []
        self._qos_text: dict[int, str] = {}
        self.counts: dict[int, int] = {}  # messages written per connection (durable or not)
        self._synced_counts: dict[int, int] = {}  # of those, durable and in metadata.yaml
        self.files: list[_FileInfo] = []  # closed files
        self._open_info: _FileInfo | None = None  # the open sqlite3 file as far as it is synced
        self._storage: _Storage | None = None
        self._file_count = 0
        self._file_start = 2**63 - 1
        self._file_end = 0
        self._file_written = 0  # messages in the open file
        self._closed = False
        self.aborted = False

    # -- life cycle ---------------------------------------------------------------------------
    def __enter__(self) -> BagWriter:
        """Open the bag (:meth:`open`, with its errors) and return this writer."""
        self.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, traceback: TracebackType | None
    ) -> Literal[False]:
        """Close the bag (:meth:`close`, with its errors), also when the block raised; never swallows an error."""
        self.close()
        return False

    def open(self) -> None:
        """Create the bag folder (never an existing path) and its first file.

        Raises:
            BagWriteError: the path exists already (a bag is never overwritten), the folder cannot be
                created, or its first file or metadata.yaml cannot be written.

        """
        if os.path.lexists(self.path):
            raise BagWriteError(f"output {self.path} exists already; refusing to overwrite it")
        try:
            self.path.mkdir(mode=0o755, parents=True)
        except OSError as exc:
            raise BagWriteError(f"cannot create bag folder {self.path}: {exc.strerror or exc}") from exc
        self._open_file()
        self._write_metadata()

    def add_topic(self, topic: str, msgtype: str, *, qos: Sequence[Qos] = ()) -> Connection:
        """Register a topic (once) with its type and the QoS profiles offered by its publishers.

        Raises:
            BagWriteError: the bag is not open (or closed), the topic was added before, its type is not
                in the ROS 2 Jazzy type store, or the file cannot be written.

        """
        if self._storage is None:
            raise BagWriteError(f"bag {self.path} is not open")
        msgtype = ros_type_name(msgtype)
        if any(c.topic == topic for c in self.connections):
            raise BagWriteError(f"topic {topic} added twice")
        try:
            msgdef, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
            digest = self.typestore.hash_rihs01(msgtype)
        except Exception as exc:  # rosbags raises several types for an unknown type
            raise BagWriteError(f"message type {msgtype} of {topic} is not in the ROS 2 Jazzy type store") from exc
        connection = Connection(
            id=len(self.connections) + 1,
            topic=topic,
            msgtype=msgtype,
            msgdef=MessageDefinition(MessageDefinitionFormat.MSG, msgdef),
            digest=digest,
            msgcount=0,
            ext=ConnectionExtRosbag2(serialization_format="cdr", offered_qos_profiles=list(qos)),
            owner=self,
        )
        self.connections.append(connection)
        self._qos_text[connection.id] = yaml.safe_dump(dump_qos_v9(list(qos)), default_flow_style=False).strip()
        self.counts[connection.id] = 0
        self._synced_counts[connection.id] = 0
        self._guard(lambda: self._register(connection, new_type=True))
        if isinstance(self._storage, _SqliteFile):
            self.sync()  # the topic is in the file and in metadata.yaml before its first message
        return connection

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        """Append one serialized (CDR) message, ``timestamp`` in ns.

        Raises:
            BagWriteError: the bag is not open (or closed), or the file cannot be written (a full disk,
                the folder removed); the writer has then aborted (see the class).

        """
        storage = self._storage
        if storage is None:
            raise BagWriteError(f"bag {self.path} is closed")
        try:
            self._guard(lambda: storage.write(connection, timestamp, data))
        except BagWriteError:
            self.abort()  # what is not synced is lost; the synced part and metadata.yaml stay a valid bag
            raise
        self.counts[connection.id] += 1
        self._file_written += 1
        self._file_start = min(self._file_start, timestamp)
        self._file_end = max(self._file_end, timestamp)

    @property
    def message_count(self) -> int:
        """Messages durable in the bag as it is on disk now (and listed in metadata.yaml)."""
        return sum(self._synced_counts.values())

    @property
    def pending(self) -> int:
        """Messages written but not yet durable (lost if the process is killed now)."""
        return sum(self.counts.values()) - sum(self._synced_counts.values())

    @property
    def file_count(self) -> int:
        """Files the bag lists now (closed ones and the open sqlite3 file)."""
        return len(self.files) + (self._open_info is not None)

    def sync(self) -> None:
        """Make every message written so far durable and listed in metadata.yaml.

        sqlite3: commit and checkpoint into the one open file; MCAP: close the open file into the bag.
        Nothing to do once the bag is closed.

        Raises:
            BagWriteError: the commit, the checkpoint or metadata.yaml cannot be written (the space a
                checkpoint needs is reserved first, so a full disk fails before it); the writer has
                then aborted.

        """
        if self._storage is None or (self.pending == 0 and not isinstance(self._storage, _SqliteFile)):
            return
        if not isinstance(self._storage, _SqliteFile):
            self.split()
            return
        storage = self._storage
        try:
            self._guard(storage.sync)
        except BagWriteError:
            self.abort()
            raise
        count = self._file_written
        start, end = (self._file_start, self._file_end) if count else (0, 0)
        assert self._open_info is not None
        self._open_info = _FileInfo(self._open_info.path, start, end, count)
        self._synced_counts = dict(self.counts)
        self._write_metadata()

    def split(self) -> None:
        """Close the open file into the bag (if it has messages) and start a new one.

        Raises:
            BagWriteError: the open file cannot be closed or the next one created; the writer has then
                aborted.

        """
        if self._storage is None or self._file_written == 0:
            return
        self._close_file()
        self._open_file()
        self._write_metadata()  # lists the new file (sqlite3) from its start

    def close(self) -> None:
        """Close the last file and write the final metadata.yaml; the bag is complete afterwards.

        Closing a closed (or aborted, or never opened) writer does nothing.

        Raises:
            BagWriteError: the last file or metadata.yaml cannot be written; the writer has then aborted
                and the bag holds what was synced.

        """
        if self._closed or self._storage is None:
            return
        if self._file_written or not self.files:
            self._close_file()  # a bag has at least one file, even an empty one
        else:
            storage, self._storage = self._storage, None
            storage.abort()
            Path(storage.path).unlink(missing_ok=True)
            self._open_info = None
            self._write_metadata()
        self._closed = True

    def abort(self) -> None:
        """Drop what is not synced after an error; the synced part and metadata.yaml stay valid. Never raises."""
        storage, self._storage = self._storage, None
        self.aborted = True
        if storage is not None:
            try:
                storage.abort()
            except Exception:
                pass
        self._closed = True

    # -- internals ----------------------------------------------------------------------------
    def _guard(self, action: Any) -> None:
        try:
            action()
        except (OSError, sqlite3.Error) as exc:
            raise BagWriteError(f"cannot write bag {self.path}: {exc}") from exc

    def _register(self, connection: Connection, *, new_type: bool) -> None:
        assert self._storage is not None
        if new_type and all(c.msgtype != connection.msgtype for c in self.connections[:-1]):
            self._storage.add_msgtype(connection)
        self._storage.add_connection(connection, self._qos_text[connection.id])

    def _file_name(self) -> str:
        return f"{self.path.name}_{self._file_count}.{_EXTENSION[self.storage_id]}"

    def _open_file(self) -> None:
        def open_storage() -> None:
            storage: _Storage
            if self.storage_id == "sqlite3":
                # Under its final name from the start: the bag lists it while it is being written.
                storage = _SqliteFile(self.path / self._file_name())
                self._open_info = _FileInfo(self._file_name(), 0, 0, 0)
            else:
                storage = McapWriter(self.path, CompressionMode.NONE)
            self._storage = storage
            seen: set[str] = set()
            for connection in self.connections:
                if connection.msgtype not in seen:
                    storage.add_msgtype(connection)
                    seen.add(connection.msgtype)
                storage.add_connection(connection, self._qos_text[connection.id])
            if isinstance(storage, _SqliteFile):
                storage.sync()

        self._guard(open_storage)
        self._file_start, self._file_end, self._file_written = 2**63 - 1, 0, 0

    def _close_file(self) -> None:
        storage, self._storage = self._storage, None
        assert storage is not None
        name = self._file_name()
        count = self._file_written
        start, end = (self._file_start, self._file_end) if count else (0, 0)
        info = _FileInfo(name, start, end, count)

        def finish() -> None:
            metadata = self._metadata([*self.files, info], self.counts)
            storage.close(BAG_VERSION, yaml.safe_dump(metadata, default_flow_style=False))
            if Path(storage.path) != self.path / name:
                os.replace(storage.path, self.path / name)

        try:
            self._guard(finish)
        except BagWriteError:
            self.abort()
            raise
        self.files.append(info)
        self._open_info = None
        self._synced_counts = dict(self.counts)
        self._file_count += 1
        self._write_metadata()

    def _metadata(self, files: Sequence[_FileInfo], per_topic: dict[int, int]) -> dict[str, Any]:
        """rosbag2's bagfile information (version 9) for ``files`` holding ``per_topic`` messages."""
        if any(f.count for f in files):
            start = min(f.start for f in files if f.count)
            end = max(f.end for f in files if f.count)
        else:
            start = end = 0
        in_files = sum(per_topic.values())
        return {
            "version": BAG_VERSION,
            "storage_identifier": self.storage_id,
            "relative_file_paths": [f.path for f in files],
            "duration": {"nanoseconds": max(0, end - start)},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": in_files,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": c.topic,
                        "type": c.msgtype,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": dump_qos_v9(list(c.ext.offered_qos_profiles))
                        if isinstance(c.ext, ConnectionExtRosbag2)
                        else [],
                        "type_description_hash": c.digest,
                    },
                    "message_count": per_topic.get(c.id, 0),
                }
                for c in self.connections
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": f.path,
                    "starting_time": {"nanoseconds_since_epoch": f.start},
                    "duration": {"nanoseconds": max(0, f.end - f.start)},
                    "message_count": f.count,
                }
                for f in files
            ],
            "custom_data": self.custom_data,
            "ros_distro": "jazzy",
        }

    def _write_metadata(self) -> None:
        """metadata.yaml for what is durable (closed files, the open sqlite3 file as synced), replaced atomically."""
        files = [*self.files, *([self._open_info] if self._open_info is not None else [])]
        info = self._metadata(files, self._synced_counts)
        text = yaml.safe_dump({"rosbag2_bagfile_information": info}, default_flow_style=False)
        tmp = self.path / "metadata.yaml.tmp"

        def replace() -> None:
            with open(tmp, "w", encoding="utf8") as handle:
                handle.write(text)
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(tmp, self.path / "metadata.yaml")

        self._guard(replace)
