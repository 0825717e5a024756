"""Recording to rosbag2 (MCAP by default, or sqlite3) and reading bags back.

rosbag2 itself is not on PyPI; ``rosbags`` (pure Python) writes bags that ``ros2
bag`` reads, with a valid ``metadata.yaml``. Messages are written as the CDR bytes
received from a raw subscription, so recording never deserialises. The suite's own
message types (``rpa_interfaces``) are registered in the typestore from their
``.msg`` files so that readers can decode them. No rclpy import here.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rpa_common.errors import UserError


class RecordingError(UserError):
    """A bag that cannot be written or read."""


def typestore(extra_msg_dirs: Iterable[Path] = ()) -> Any:
    """The ROS 2 Jazzy typestore plus every ``<pkg>/msg/*.msg`` in ``extra_msg_dirs``.

    Each directory is a package's ``share/<pkg>/msg`` (its parent's name is the package).
    """
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for msg_dir in map(Path, extra_msg_dirs):
        pkg = msg_dir.parent.name
        for f in sorted(msg_dir.glob("*.msg")):
            types.update(get_types_from_msg(f.read_text(), f"{pkg}/msg/{f.stem}"))
    if types:
        store.register(types)
    return store


def interface_msg_dirs() -> list[Path]:
    """``share/rpa_interfaces/msg`` of the installed workspace, if it can be found."""
    try:
        from ament_index_python.packages import get_package_share_directory

        d = Path(get_package_share_directory("rpa_interfaces")) / "msg"
        return [d] if d.is_dir() else []
    except Exception:
        return []


@dataclass
class TopicStats:
    msgtype: str
    messages: int = 0
    bytes: int = 0
    dropped: int = 0


@dataclass
class BagWriter:
    """Writes raw CDR messages to a rosbag2 bag from a background thread.

    ``write()`` only enqueues (bounded queue; a full queue drops the message and
    counts it), so a 30 fps image stream never waits on the disk.
    """

    path: Path
    storage: str = "mcap"
    queue_size: int = 256
    store: Any = None
    stats: dict[str, TopicStats] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.storage not in ("mcap", "sqlite3"):
            raise RecordingError(f"storage must be 'mcap' or 'sqlite3', got '{self.storage}'")
        self.path = Path(self.path)
        if self.path.exists():
            raise RecordingError(f"bag {self.path} already exists (rosbag2 will not overwrite)")
        if not self.path.parent.is_dir():
            raise RecordingError(f"folder {self.path.parent} does not exist")
        self.store = self.store or typestore(interface_msg_dirs())
        self._topics: set[str] = set()
        self._q: queue.Queue = queue.Queue(self.queue_size)
        self._error: Exception | None = None
        self._opened = threading.Event()
        # sqlite3 objects may only be used by the thread that made them: the writer
        # thread owns the rosbags Writer from open to close.
        self._thread = threading.Thread(target=self._run, name="bag-writer", daemon=True)
        self._thread.start()
        self._opened.wait()
        if self._error is not None:
            raise RecordingError(f"cannot create bag {self.path}: {self._error}")

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Declare a topic; ``msgtype`` as ``pkg/msg/Name`` (``pkg/Name`` is accepted)."""
        if topic in self._topics:
            return
        if msgtype.count("/") == 1:
            pkg, name = msgtype.split("/")
            msgtype = f"{pkg}/msg/{name}"
        if msgtype not in self.store.fielddefs:
            raise RecordingError(f"unknown message type {msgtype} for {topic}")
        self._topics.add(topic)
        self.stats[topic] = TopicStats(msgtype)
        self._q.put(("topic", topic, msgtype))  # blocking put: a connection is never dropped

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> bool:
        st = self.stats[topic]
        try:
            self._q.put_nowait(("msg", topic, timestamp_ns, bytes(data)))
        except queue.Full:
            st.dropped += 1
            return False
        st.messages += 1
        st.bytes += len(data)
        return True

    def _run(self) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
        try:
            writer = Writer(self.path, version=9, storage_plugin=plugin)
            writer.open()
        except Exception as exc:
            self._error = exc
            self._opened.set()
            return
        self._opened.set()
        conns: dict[str, Any] = {}
        while True:
            item = self._q.get()
            if item is None:
                break
            if self._error is not None:
                continue
            try:
                if item[0] == "topic":
                    conns[item[1]] = writer.add_connection(item[1], item[2], typestore=self.store)
                else:
                    writer.write(conns[item[1]], item[2], item[3])
            except Exception as exc:  # disk full etc.: keep the first error, stop writing
                self._error = exc
        writer.close()

    def close(self) -> None:
        self._q.put(None)
        self._thread.join()
        if self._error is not None:
            raise RecordingError(f"writing {self.path} failed: {self._error}")


@dataclass
class BagMessage:
    topic: str
    msgtype: str
    timestamp_ns: int
    msg: Any


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Decoded messages of a rosbag2 bag (MCAP or sqlite3), in log-time order."""
    from rosbags.highlevel import AnyReader

    path = Path(path)
    if not (path / "metadata.yaml").is_file():
        raise RecordingError(f"{path} is not a rosbag2 bag (no metadata.yaml)")
    store = typestore(interface_msg_dirs())
    try:
        with AnyReader([path], default_typestore=store) as reader:
            wanted = set(topics) if topics is not None else None
            conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
            for conn, t, raw in reader.messages(connections=conns):
                yield BagMessage(conn.topic, conn.msgtype, t, reader.deserialize(raw, conn.msgtype))
    except RecordingError:
        raise
    except Exception as exc:
        raise RecordingError(f"cannot read bag {path}: {exc}") from None
