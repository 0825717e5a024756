"""Recording to rosbag2 (MCAP by default, or sqlite3), crash-safe, and reading bags back.

rosbag2 itself is not on PyPI; ``rosbags`` (pure Python) writes bags that ``ros2
bag`` reads, with a valid ``metadata.yaml``. Messages are written as the CDR bytes
received from a raw subscription, so recording never deserialises. The suite's own
message types (``rpa_interfaces``) are registered in the typestore from their
``.msg`` files so that readers can decode them. No rclpy import here.

Crash safety: every ``flush_period_s`` (1 s) the writer thread closes the pending MCAP
chunk and flushes (optionally fsyncs) the file, or commits the sqlite3 transaction, and
rewrites ``metadata.yaml`` atomically (tmp + ``os.replace``) for what is on disk. After
``kill -9`` or a power cut the bag has lost at most that last period: :func:`read_bag` reads
an MCAP that was never closed sequentially (no summary needed), and :func:`reindex`
(``recorder --reindex BAG``, like ``ros2 bag reindex``) repairs it in place for every
reader: it cuts the file after its last complete chunk, appends the message indexes,
summary and footer, and rebuilds ``metadata.yaml`` from what the file holds. A write error
(a full disk) stops the writing at once, is reported, and the bag is salvaged the same way.
The MCAP records are read and written by the ``mcap`` library (``StreamReader``,
``mcap.records``); only the file offsets of an in-place repair are computed here.
"""

from __future__ import annotations

import contextlib
import os
import queue
import sqlite3
import sys
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace
from io import BytesIO, StringIO
from pathlib import Path
from typing import Any

from rpa_common.errors import UserError
from rpa_common.workers import Worker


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
    messages: int = 0  # accepted for writing
    bytes: int = 0
    dropped: int = 0   # queue full, or refused after a write error


# --------------------------------------------------------------------------- metadata.yaml

def _dump_yaml(obj: Any) -> str:
    from ruamel.yaml import YAML

    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    s = StringIO()
    yaml.dump(obj, s)
    return s.getvalue()


def _load_yaml(text: str) -> Any:
    from ruamel.yaml import YAML

    return YAML(typ="safe").load(text)


def offered_qos(profile: Any) -> Any:
    """A publisher's offered QoS (an rclpy ``QoSProfile``, as ``get_publishers_info_by_topic`` gives it)
    as a rosbags ``Qos``: what rosbag2 keeps per topic in ``offered_qos_profiles``. Durations as
    sec + nsec (infinite, rmw's 2**63 - 1 ns, is 9223372036 s 854775807 ns, as Jazzy writes it)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    def enum(cls: Any, value: Any) -> Any:
        return cls.__members__.get(getattr(value, "name", str(value)).upper(), cls.UNKNOWN)

    def duration(d: Any) -> Any:
        sec, nsec = divmod(int(getattr(d, "nanoseconds", 0)), 1_000_000_000)
        return QosTime(sec, nsec)

    return Qos(enum(QosHistory, profile.history), int(profile.depth), enum(QosReliability, profile.reliability),
               enum(QosDurability, profile.durability), duration(profile.deadline), duration(profile.lifespan),
               enum(QosLiveliness, profile.liveliness), duration(profile.liveliness_lease_duration),
               bool(profile.avoid_ros_namespace_conventions))


@dataclass
class _TopicInfo:
    name: str
    msgtype: str
    count: int = 0
    qos: Any = ()  # list of QoS dicts, or the YAML string rosbag2 keeps in the MCAP channel
    digest: str = ""
    serialization_format: str = "cdr"


ROS_DISTRO = "jazzy"
"""``ros_distro`` of metadata.yaml (and of the MCAP's embedded copy, and sqlite3's schema table), as
rosbag2 Jazzy writes it (rosbags' writer says ``rosbags``)."""


def _jazzy_mcap_storage(st: Any) -> None:
    """Make rosbags' MCAP storage write what rosbag2 Jazzy writes: each channel's metadata has
    ``topic_type_hash`` (the type's RIHS01) beside ``offered_qos_profiles``, and the embedded
    ``serialized_metadata`` says ``ros_distro: jazzy``. rosbags' ``add_connection`` writes the
    channel record at once, so it is replaced (the same record, one more metadata entry)."""
    from rosbags.rosbag2.storage_mcap import Channel, write_channel, write_string

    def add_connection(connection: Any, offered_qos_profiles: str) -> None:
        meta = BytesIO()
        for key, value in (("offered_qos_profiles", offered_qos_profiles), ("topic_type_hash", connection.digest)):
            write_string(meta, key)
            write_string(meta, value)
        st.channels.append(Channel(connection.id, connection.msgtype, connection.topic,
                                   connection.ext.serialization_format, meta.getvalue()))
        st.channel_stats[connection.id] = 0
        write_channel(st.chunk.bio, st.channels[-1], st.schemas)

    close = st.close

    def close_as_jazzy(version: int, metadata: str) -> None:
        data = _load_yaml(metadata)
        data["ros_distro"] = ROS_DISTRO
        close(version, _dump_yaml(data).strip())

    st.add_connection = add_connection
    st.close = close_as_jazzy


def _set_ros_distro(bag: Path, fsync: bool) -> None:
    """metadata.yaml as rosbags' writer left it, with rosbag2's ``ros_distro``."""
    meta = _load_yaml((bag / "metadata.yaml").read_text())
    meta["rosbag2_bagfile_information"]["ros_distro"] = ROS_DISTRO
    write_metadata(bag, meta, fsync=fsync)


def _metadata(storage_id: str, file_name: str, topics: Iterable[_TopicInfo], start_ns: int, end_ns: int) -> dict:
    """``metadata.yaml`` content, version 9, as rosbag2 (and rosbags' writer) writes it."""
    topics = list(topics)
    count = sum(t.count for t in topics)
    start = start_ns if count else 0
    duration = max(0, end_ns - start_ns) if count else 0
    entries = []
    for t in topics:
        qos = t.qos
        if isinstance(qos, str):
            try:
                qos = _load_yaml(qos) or []
            except Exception:
                qos = []
        entries.append({"topic_metadata": {"name": t.name, "type": t.msgtype,
                                           "serialization_format": t.serialization_format,
                                           "offered_qos_profiles": list(qos or []),
                                           "type_description_hash": t.digest},
                        "message_count": t.count})
    return {"rosbag2_bagfile_information": {
        "version": 9, "storage_identifier": storage_id, "relative_file_paths": [file_name],
        "duration": {"nanoseconds": duration}, "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count, "topics_with_message_count": entries,
        "compression_format": "", "compression_mode": "",
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": count}],
        "custom_data": None, "ros_distro": ROS_DISTRO}}


def write_metadata(bag: Path, meta: dict, fsync: bool = False) -> None:
    """Replace ``bag/metadata.yaml`` atomically (tmp + os.replace): a reader sees the old or the new one."""
    tmp = bag / "metadata.yaml.tmp"
    with open(tmp, "w", encoding="utf8") as f:
        f.write(_dump_yaml(meta))
        if fsync:
            f.flush()
            os.fsync(f.fileno())
    os.replace(tmp, bag / "metadata.yaml")


# --------------------------------------------------------------------------- MCAP (the mcap library)
# MCAP (https://mcap.dev/spec): magic, then records of opcode u8 + length u64 + body. Records are
# parsed and serialised by the ``mcap`` library (``StreamReader``, ``mcap.records``); what is
# written here is only what it has no API for: where each record starts in the file (a cut file
# is repaired in place, after its last complete chunk) and each message's offset inside its chunk
# (the message index), and the layout of a summary appended to an existing data section (mcap's
# ``Writer`` only writes a file from its start).

MCAP_MAGIC = b"\x89MCAP0\r\n"
_TAIL = 29 + len(MCAP_MAGIC)  # a footer record (opcode, length, 20 bytes) and the closing magic


@dataclass
class _Chunk:
    start: int                # file offset of the chunk record
    length: int               # bytes of the record (opcode and length included)
    t0: int
    t1: int
    compression: str
    compressed_size: int
    uncompressed_size: int
    index: dict[int, list[tuple[int, int]]]   # channel -> [(log time, offset in the chunk)]
    index_offsets: dict[int, int] = field(default_factory=dict)
    index_end: int = 0        # file offset after its message index records


@dataclass
class McapScan:
    """What a sequential read of an MCAP file found (no summary needed)."""

    size: int
    header_end: int
    schemas: dict[int, Any]   # id -> mcap.records.Schema
    channels: dict[int, Any]  # id -> mcap.records.Channel
    chunks: list[_Chunk]
    finished: bool            # has a data end, a summary and a footer: every reader opens it
    stopped: str              # why the scan stopped before the end ("" when it did not)
    complete_end: int = 0     # file offset after the last complete record

    def counts(self) -> dict[int, int]:
        out: dict[int, int] = defaultdict(int)
        for c in self.chunks:
            for cid, entries in c.index.items():
                out[cid] += len(entries)
        return dict(out)

    @property
    def message_count(self) -> int:
        return sum(self.counts().values())


def _chunk_records(chunk: Any) -> Iterator[tuple[int, Any]]:
    """``(offset in the uncompressed chunk, record)`` of each schema, channel and message of an
    ``mcap.records.Chunk``: ``mcap.stream_reader.breakup_chunk``, keeping the offsets it drops."""
    from mcap.opcode import Opcode
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import get_chunk_data_stream

    readers = {Opcode.MESSAGE: Message.read, Opcode.SCHEMA: lambda s, _n: Schema.read(s),
               Opcode.CHANNEL: lambda s, _n: Channel.read(s)}

    stream, size = get_chunk_data_stream(chunk)
    while size - stream.count >= 9:
        pos = stream.count
        opcode, length = stream.read1(), stream.read8()
        if pos + 9 + length > size:
            return
        read = readers.get(opcode)
        record = read(stream, length) if read else None
        stream.read(pos + 9 + length - stream.count)  # what the record holds beyond the fields read
        if record is not None:
            yield pos, record


def _ends_in_footer(f: Any, size: int) -> bool:
    """Whether the open MCAP file ``f`` of ``size`` bytes ends in a footer and the magic."""
    from mcap.opcode import Opcode

    if size < len(MCAP_MAGIC) + _TAIL:
        return False
    f.seek(size - _TAIL)
    tail = f.read(_TAIL)
    return tail[-8:] == MCAP_MAGIC and tail[0] == Opcode.FOOTER


def _records(f: Any, emit_chunks: bool) -> Iterator[tuple[int, Any]]:
    """``(file offset after the record, record)`` as mcap's ``StreamReader`` reads the open file ``f``
    from its start, until the footer or the first record that is cut or cannot be read (the
    ``RecordingError`` raised then says where)."""
    from mcap.stream_reader import StreamReader

    it = iter(StreamReader(f, emit_chunks=emit_chunks, record_size_limit=None).records)
    while True:
        pos = f.tell()
        try:
            record = next(it)
        except StopIteration:
            return
        except Exception as exc:  # EndOfFile at a cut, a bad length or compression: the end of what is whole
            raise _Cut(pos, exc) from None
        yield f.tell(), record


class _Cut(Exception):
    def __init__(self, pos: int, exc: BaseException) -> None:
        super().__init__(f"incomplete or unreadable record at byte {pos} ({type(exc).__name__})")
        self.pos = pos


def scan_mcap(path: Path) -> McapScan:
    """Read an MCAP file record by record (mcap's ``StreamReader``), as far as its records are complete.

    Works on a file cut anywhere (a killed recorder, a power cut): it stops at the first
    incomplete or undecodable record and says why in ``stopped``.
    """
    from mcap.records import Channel, Chunk, DataEnd, Footer, Header, MessageIndex, Schema

    path = Path(path)
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if f.read(8) != MCAP_MAGIC:
            raise RecordingError(f"{path} is not an MCAP file" + (" (it is empty)" if size == 0 else ""))
        f.seek(0)
        schemas: dict[int, Any] = {}
        channels: dict[int, Any] = {}
        chunks: list[_Chunk] = []
        pos, header_end, data_end, stopped = 8, 8, False, ""
        try:
            for end, rec in _records(f, emit_chunks=True):
                if isinstance(rec, (DataEnd, Footer)):
                    data_end = isinstance(rec, DataEnd)
                    break
                if isinstance(rec, Header):
                    header_end = end
                elif isinstance(rec, Chunk):
                    try:
                        chunks.append(_index_chunk(pos, end, rec, schemas, channels))
                    except Exception as exc:
                        stopped = f"undecodable chunk at byte {pos}: {exc}"
                        break
                elif isinstance(rec, MessageIndex) and chunks:
                    chunks[-1].index_offsets[rec.channel_id] = pos
                    chunks[-1].index_end = end
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                pos = end
        except _Cut as cut:
            stopped = "" if cut.pos == size else str(cut)
        finished = data_end and _ends_in_footer(f, size)
    return McapScan(size, header_end, schemas, channels, chunks, finished, stopped, pos)


def _index_chunk(pos: int, end: int, chunk: Any, schemas: dict[int, Any], channels: dict[int, Any]) -> _Chunk:
    """A chunk's message index; the schemas and channels inside it go to the tables."""
    from mcap.records import Channel, Message, Schema

    index: dict[int, list[tuple[int, int]]] = defaultdict(list)
    for ipos, rec in list(_chunk_records(chunk)):
        if isinstance(rec, Message):
            index[rec.channel_id].append((rec.log_time, ipos))
        elif isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
    return _Chunk(pos, end - pos, chunk.message_start_time, chunk.message_end_time, chunk.compression,
                  len(chunk.data), chunk.uncompressed_size, dict(index), index_end=end)


def mcap_finished(path: Path) -> bool:
    """Whether an MCAP file ends in a footer (cheap: reads its last 37 bytes)."""
    try:
        with open(path, "rb") as f:
            return _ends_in_footer(f, os.fstat(f.fileno()).st_size)
    except OSError:
        return False


def _finish_mcap(path: Path, scan: McapScan, serialized_metadata: str) -> None:
    """Cut ``path`` after its last complete chunk and append message indexes, summary and footer.

    In place, so it needs only a few kB of free space (a full disk): mcap's ``Writer`` would
    rewrite the whole file. The records are ``mcap.records``, serialised by the library; the
    offsets are where they land after the cut. Earlier chunks keep their message indexes; the
    last one's are written anew (they may have been cut).
    """
    from mcap.data_stream import RecordBuilder
    from mcap.opcode import Opcode
    from mcap.records import (
        ChunkIndex,
        DataEnd,
        Footer,
        Header,
        MessageIndex,
        Metadata,
        MetadataIndex,
        Statistics,
        SummaryOffset,
    )

    last = scan.chunks[-1] if scan.chunks else None
    cut = last.start + last.length if last else scan.header_end
    out = RecordBuilder()

    def at() -> int:
        return cut + out.count

    if scan.header_end <= 8:  # cut inside the header record: write it again
        Header("ros2", "rpa_vision_bringup reindex").write(out)
    if last is not None:
        last.index_offsets = {}
        for cid, entries in sorted(last.index.items()):
            last.index_offsets[cid] = at()
            MessageIndex(cid, entries).write(out)
        last.index_end = at()
    meta_start = at()
    Metadata("rosbag2", {"serialized_metadata": serialized_metadata}).write(out)
    meta_end = at()
    DataEnd(0).write(out)
    schema_start = at()
    for s in sorted(scan.schemas.values(), key=lambda s: s.id):
        s.write(out)
    channel_start = at()
    for c in sorted(scan.channels.values(), key=lambda c: c.id):
        c.write(out)
    chunk_index_start = at()
    for c in scan.chunks:
        ChunkIndex(message_start_time=c.t0, message_end_time=c.t1, chunk_start_offset=c.start, chunk_length=c.length,
                   message_index_offsets=dict(sorted(c.index_offsets.items())),
                   message_index_length=c.index_end - c.start - c.length, compression=c.compression,
                   compressed_size=c.compressed_size, uncompressed_size=c.uncompressed_size).write(out)
    meta_index_start = at()
    MetadataIndex(meta_start, meta_end - meta_start, "rosbag2").write(out)
    stats_start = at()
    counts = scan.counts()
    with_msgs = [c for c in scan.chunks if any(c.index.values())]
    Statistics(message_count=sum(counts.values()), schema_count=len(scan.schemas), channel_count=len(scan.channels),
               attachment_count=0, metadata_count=1, chunk_count=len(scan.chunks),
               message_start_time=min((c.t0 for c in with_msgs), default=0),
               message_end_time=max((c.t1 for c in with_msgs), default=0),
               channel_message_counts=dict(sorted(counts.items()))).write(out)
    summary_offset_start = at()
    groups = ((Opcode.SCHEMA, schema_start, channel_start), (Opcode.CHANNEL, channel_start, chunk_index_start),
              (Opcode.CHUNK_INDEX, chunk_index_start, meta_index_start),
              (Opcode.METADATA_INDEX, meta_index_start, stats_start),
              (Opcode.STATISTICS, stats_start, summary_offset_start))
    for op, a, b in groups:
        if b > a:
            SummaryOffset(op, a, b - a).write(out)
    Footer(schema_start, summary_offset_start, 0).write(out)
    data = out.end() + MCAP_MAGIC
    fd = os.open(path, os.O_RDWR)
    try:
        saved = os.pread(fd, max(0, os.fstat(fd).st_size - cut), cut)
        try:
            _pwrite_all(fd, data, cut)
            os.ftruncate(fd, cut + len(data))
            os.fsync(fd)
        except OSError:
            # No room for the summary: put back what was there, so that nothing complete is lost.
            with contextlib.suppress(OSError):
                _pwrite_all(fd, saved, cut)
                os.ftruncate(fd, cut + len(saved))
            raise
    finally:
        os.close(fd)


def _pwrite_all(fd: int, data: bytes, offset: int) -> None:
    view = memoryview(data)
    while view:
        n = os.pwrite(fd, view, offset)
        view, offset = view[n:], offset + n


# --------------------------------------------------------------------------- repair (reindex)

@dataclass
class RepairReport:
    bag: Path
    storage: str
    messages: int
    topics: dict[str, int]
    repaired: bool       # False: the storage file was already complete (metadata.yaml rebuilt anyway)
    note: str = ""

    def line(self) -> str:
        what = "repaired" if self.repaired else "checked (already complete)"
        return (f"{what} {self.bag}: {self.messages} messages on {len(self.topics)} topics, "
                f"metadata.yaml rebuilt" + (f"; {self.note}" if self.note else ""))


def _old_metadata(bag: Path) -> dict:
    try:
        return _load_yaml((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"] or {}
    except Exception:
        return {}


def _storage_file(bag: Path) -> tuple[str, Path]:
    old = _old_metadata(bag)
    for name in old.get("relative_file_paths") or []:
        p = bag / Path(name).name
        if p.is_file():
            return ("sqlite3" if p.suffix == ".db3" else "mcap"), p
    for suffix, sid in ((".mcap", "mcap"), (".db3", "sqlite3")):
        files = sorted(bag.glob(f"*{suffix}"))
        if files:
            return sid, files[0]
    raise RecordingError(f"{bag} holds no .mcap or .db3 file")


def _digests(bag: Path) -> dict[str, str]:
    return {t["topic_metadata"]["name"]: t["topic_metadata"].get("type_description_hash", "")
            for t in _old_metadata(bag).get("topics_with_message_count") or [] if "topic_metadata" in t}


def _mcap_topics(scan: McapScan, digests: dict[str, str]) -> list[_TopicInfo]:
    counts = scan.counts()
    out = []
    for c in sorted(scan.channels.values(), key=lambda c: c.id):
        schema = scan.schemas.get(c.schema_id)
        out.append(_TopicInfo(c.topic, schema.name if schema else "", counts.get(c.id, 0),
                              c.metadata.get("offered_qos_profiles", ""),
                              digests.get(c.topic) or c.metadata.get("topic_type_hash", ""), c.message_encoding))
    return out


def _mcap_summary(scan: McapScan, digests: dict[str, str]) -> tuple[list[_TopicInfo], int, int]:
    with_msgs = [c for c in scan.chunks if any(c.index.values())]
    return (_mcap_topics(scan, digests), min((c.t0 for c in with_msgs), default=0),
            max((c.t1 for c in with_msgs), default=0))


def reindex(bag: str | Path) -> RepairReport:
    """Make a bag that was not closed (``kill -9``, a crash, a full disk) whole again, like ``ros2 bag reindex``.

    MCAP: cut after the last complete chunk and append the summary and footer (in place).
    sqlite3: keep the committed rows. Then rebuild ``metadata.yaml`` (message counts,
    start and duration, topics with their types and offered QoS) from what the file holds.
    """
    bag = Path(bag)
    if not bag.is_dir():
        raise RecordingError(f"bag not found: {bag}")
    storage, file = _storage_file(bag)
    digests = _digests(bag)
    if storage == "mcap":
        scan = scan_mcap(file)
        topics, t0, t1 = _mcap_summary(scan, digests)
        meta = _metadata("mcap", file.name, topics, t0, t1)
        error: OSError | None = None
        repaired = not scan.finished
        note = ""
        if repaired:
            lost = scan.size - scan.complete_end
            notes = [f"dropped {lost} bytes of an incomplete record"] if lost > 0 else []
            # On a full disk the summary may not fit after the last chunk: give up the last
            # chunks (each at most one flush period) until it does, rather than leave a file
            # that only a sequential reader opens.
            for drop in range(min(len(scan.chunks), 8) + 1):
                part = replace(scan, chunks=scan.chunks[:len(scan.chunks) - drop])
                topics, t0, t1 = _mcap_summary(part, digests)
                meta = _metadata("mcap", file.name, topics, t0, t1)
                try:
                    _finish_mcap(file, part, _dump_yaml(meta["rosbag2_bagfile_information"]).strip())
                except OSError as exc:
                    error = exc
                    continue
                if drop:
                    notes.append(f"gave up the last {drop} chunks to make room for the index")
                break
            else:
                topics, t0, t1 = _mcap_summary(scan, digests)
                meta = _metadata("mcap", file.name, topics, t0, t1)
                notes.append(f"no room for the MCAP index ({error.strerror or error}): "
                             "it reads sequentially only")
            note = "; ".join(notes)
    else:
        topics, t0, t1, repaired = _sqlite_topics(file, digests)
        meta = _metadata("sqlite3", file.name, topics, t0, t1)
        note = ""
    write_metadata(bag, meta, fsync=True)
    return RepairReport(bag, storage, sum(t.count for t in topics), {t.name: t.count for t in topics}, repaired, note)


def _sqlite_topics(db: Path, digests: dict[str, str]) -> tuple[list[_TopicInfo], int, int, bool]:
    import sqlite3

    try:
        con = sqlite3.connect(f"file:{db}", uri=True)
        try:
            cols = {r[1] for r in con.execute("PRAGMA table_info(topics)")}
            digest_col = "type_description_hash" if "type_description_hash" in cols else "''"
            rows = con.execute(
                f"SELECT topics.name, topics.type, topics.serialization_format, topics.offered_qos_profiles, "
                f"{digest_col}, count(messages.id), min(messages.timestamp), max(messages.timestamp) "
                "FROM topics LEFT JOIN messages ON topics.id == messages.topic_id "
                "GROUP BY topics.id ORDER BY topics.id").fetchall()
        finally:
            con.close()
    except sqlite3.Error as exc:
        raise RecordingError(f"cannot read {db}: {exc}") from None
    topics = [_TopicInfo(n, t, c, q or "", d or digests.get(n, ""), f) for n, t, f, q, d, c, _a, _b in rows]
    starts = [r[6] for r in rows if r[6] is not None]
    ends = [r[7] for r in rows if r[7] is not None]
    return topics, min(starts, default=0), max(ends, default=0), False


# --------------------------------------------------------------------------- writer

class BagWriter:
    """Writes raw CDR messages to a rosbag2 bag from a supervised background thread.

    ``write()`` only enqueues (bounded queue; a full queue drops the message and counts
    it), so a 30 fps image stream never waits on the disk. Every ``flush_period_s`` the
    thread closes the pending MCAP chunk and flushes the file (``fsync`` optional), or
    commits the sqlite3 transaction, then rewrites ``metadata.yaml`` for what is on disk:
    a ``kill -9`` loses at most that period (repair with :func:`reindex`).

    A topic's connection is written when its publishers' offered QoS is known
    (:meth:`set_offered_qos`), or at its first message, or at the end, whichever comes first:
    rosbag2 keeps ``offered_qos_profiles`` in the MCAP channel (and ``metadata.yaml``), and a
    channel cannot be changed once written.

    A write error (a full disk) stops the writing at once and is reported through
    ``on_error(message)``; later messages are refused (``write()`` returns False) and
    :meth:`close` keeps what was written (cut after the last good chunk, summary and
    metadata appended). An unexpected exception in the thread is reported through
    ``on_error`` too, and the thread goes on (``rpa_common.workers.Worker``).
    """

    def __init__(self, path: str | Path, storage: str = "mcap", queue_size: int = 256, store: Any = None,
                 flush_period_s: float = 1.0, fsync: bool = False,
                 on_error: Callable[[str], None] | None = None) -> None:
        if storage not in ("mcap", "sqlite3"):
            raise RecordingError(f"storage must be 'mcap' or 'sqlite3', got '{storage}'")
        self.path = Path(path)
        self.storage = storage
        if self.path.exists():
            raise RecordingError(f"bag {self.path} already exists (rosbag2 will not overwrite)")
        if not self.path.parent.is_dir():
            raise RecordingError(f"folder {self.path.parent} does not exist")
        self.store = store or typestore(interface_msg_dirs())
        self.stats: dict[str, TopicStats] = {}
        self.flush_period_s = float(flush_period_s)
        self.fsync = fsync
        self.on_error = on_error
        self.error: str | None = None       # the first write error; writing stopped there
        self.flushed_messages = 0           # messages on disk at the last flush
        self.flushes = 0
        self.result: RepairReport | None = None  # set by close() when the bag had to be salvaged
        self._topics: set[str] = set()
        self._q: queue.Queue = queue.Queue(queue_size)
        self._open_error: Exception | None = None
        self._opened = threading.Event()
        self._done = threading.Event()
        self._writer: Any = None
        self._conns: dict[str, Any] = {}
        self._pending: dict[str, str] = {}  # topic -> type: declared, connection not written yet
        self._next_flush = 0.0
        # sqlite3 objects may only be used by the thread that made them: the worker thread
        # owns the rosbags Writer from open to close (a restart runs in the same thread).
        self._worker = Worker("bag-writer", self._loop, on_error=self._on_thread_error,
                              on_give_up=self._on_give_up, backoff_s=0.05, max_backoff_s=1.0, max_restarts=20)
        self._worker.start()
        self._opened.wait()
        if self._open_error is not None:
            raise RecordingError(f"cannot create bag {self.path}: {self._open_error}")

    @property
    def thread_errors(self) -> int:
        return self._worker.errors

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Declare a topic; ``msgtype`` as ``pkg/msg/Name`` (``pkg/Name`` is accepted)."""
        if topic in self._topics:
            return
        msgtype = normalize_type(msgtype)
        if msgtype not in self.store.fielddefs:
            raise RecordingError(f"unknown message type {msgtype} for {topic}")
        self._topics.add(topic)
        self.stats[topic] = TopicStats(msgtype)
        self._q.put(("topic", topic, msgtype))  # blocking put: a connection is never dropped

    def set_offered_qos(self, topic: str, profiles: Iterable[Any]) -> None:
        """The offered QoS of ``topic``'s publishers (rosbags ``Qos``, see :func:`offered_qos`), for
        ``offered_qos_profiles``; effective when it comes before the topic's first message."""
        self._q.put(("qos", topic, list(profiles)))

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> bool:
        st = self.stats[topic]
        if self.error is not None:
            st.dropped += 1
            return False
        try:
            self._q.put_nowait(("msg", topic, timestamp_ns, bytes(data)))
        except queue.Full:
            st.dropped += 1
            return False
        st.messages += 1
        st.bytes += len(data)
        return True

    # -- the worker thread
    def _open(self) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
        try:
            writer = Writer(self.path, version=9, storage_plugin=plugin)
            writer.open()
            if self.storage == "mcap":
                _jazzy_mcap_storage(writer.storage)
            else:
                writer.storage.conn.execute("UPDATE schema SET ros_distro = ?", (ROS_DISTRO,))
            self._writer = writer
            self._flush()  # the MCAP header and a first metadata.yaml are on disk from the start
        except Exception as exc:
            self._open_error = exc
        finally:
            self._opened.set()

    def _loop(self, stop: threading.Event) -> None:
        if self._done.is_set():
            return
        if self._writer is None:
            self._open()
            if self._open_error is not None:
                self._done.set()
                return
            self._next_flush = time.monotonic() + self.flush_period_s
        while True:
            try:
                item = self._q.get(timeout=max(0.0, self._next_flush - time.monotonic()))
            except queue.Empty:
                item = "tick"
            if item is None:
                self._finish()
                return
            if item != "tick" and self.error is None:
                try:
                    self._apply(item)
                except _WRITE_ERRORS as exc:
                    self._fail(exc)
            if time.monotonic() >= self._next_flush:
                self._next_flush = time.monotonic() + self.flush_period_s
                if self.error is None:
                    try:
                        self._flush()
                    except _WRITE_ERRORS as exc:
                        self._fail(exc)

    def flush(self) -> None:
        """Ask the writer thread to flush now (it also does every ``flush_period_s``)."""
        self._q.put(("flush",))

    def _apply(self, item: tuple) -> None:
        if item[0] == "flush":
            self._flush()
        elif item[0] == "topic":
            self._pending[item[1]] = item[2]
        elif item[0] == "qos":
            self._connect(item[1], item[2])
        else:
            self._connect(item[1])
            self._writer.write(self._conns[item[1]], item[2], item[3])

    def _connect(self, topic: str, qos: list | None = None) -> None:
        """Write ``topic``'s connection if it is still pending (with ``qos`` as offered_qos_profiles)."""
        msgtype = self._pending.pop(topic, None)
        if msgtype is not None:
            self._conns[topic] = self._writer.add_connection(topic, msgtype, typestore=self.store,
                                                             offered_qos_profiles=qos or ())

    def _flush(self) -> None:
        w = self._writer
        st = w.storage
        if self.storage == "mcap":
            if st.chunk.msgs:
                st.close_chunk()
            st.bio.flush()
            if self.fsync:
                os.fsync(st.bio.fileno())
        else:
            st.conn.commit()
        from rosbags.rosbag2.metadata import dump_qos_v9

        topics = [_TopicInfo(c.topic, c.msgtype, w.counts[c.id], dump_qos_v9(c.ext.offered_qos_profiles), c.digest)
                  for c in w.connections]
        write_metadata(self.path, _metadata(self.storage, Path(st.path).name, topics, w.min_timestamp,
                                            w.max_timestamp), fsync=self.fsync)
        self.flushed_messages = sum(t.count for t in topics)
        self.flushes += 1

    def _fail(self, exc: BaseException) -> None:
        self.error = f"{type(exc).__name__}: {exc}"
        _report(self.on_error, f"writing bag {self.path} failed: {self.error}; recording stopped; the "
                               "complete messages on disk are kept (counted in the summary when the bag closes)")

    def _on_thread_error(self, exc: BaseException, restarts: int) -> None:
        _report(self.on_error, f"bag writer thread error (restart {restarts + 1}): {type(exc).__name__}: {exc}")

    def _on_give_up(self, exc: BaseException) -> None:
        if self.error is None:
            self.error = f"writer thread gave up: {type(exc).__name__}: {exc}"
        self._done.set()

    def _finish(self) -> None:
        try:
            if self.error is None:
                try:
                    for topic in list(self._pending):
                        self._connect(topic)  # never published: in the bag with no message, as rosbag2 does
                    self._writer.close()  # rosbags writes the summary and metadata.yaml
                    _set_ros_distro(self.path, self.fsync)
                    return
                except _WRITE_ERRORS as exc:
                    self._fail(exc)
            self._salvage()
        finally:
            self._done.set()

    def _salvage(self) -> None:
        """After a write error: release the file, keep what is complete, write metadata for it."""
        st = getattr(self._writer, "storage", None)
        try:
            if self.storage == "mcap":
                st.bio.close()
            else:
                st.conn.rollback()
                st.conn.close()
        except Exception:  # the failing buffer fails again on close; the file is closed regardless
            pass
        try:
            self.result = reindex(self.path)
        except Exception as exc:
            _report(self.on_error, f"could not salvage {self.path}: {type(exc).__name__}: {exc}")

    def close(self, timeout_s: float = 120.0) -> None:
        """Write what is queued, close the bag. Never raises: check ``error`` (and ``result``)."""
        if not self._done.is_set():
            self._q.put(None)
        if not self._done.wait(timeout_s):
            self.error = self.error or f"the writer did not finish within {timeout_s:g} s"
        self._worker.stop(1.0)


_WRITE_ERRORS: tuple[type[BaseException], ...] = (OSError, sqlite3.Error)


def _report(fn: Callable[[str], None] | None, message: str) -> None:
    if fn is None:
        print(message, file=sys.stderr, flush=True)
        return
    with contextlib.suppress(Exception):
        fn(message)


def normalize_type(msgtype: str) -> str:
    """``pkg/Name`` -> ``pkg/msg/Name``; ``pkg/msg/Name`` unchanged."""
    msgtype = msgtype.strip()
    if msgtype.count("/") == 1:
        pkg, name = msgtype.split("/")
        return f"{pkg}/msg/{name}"
    return msgtype


# --------------------------------------------------------------------------- reading

@dataclass
class BagMessage:
    topic: str
    msgtype: str
    timestamp_ns: int
    msg: Any


def bag_state(path: str | Path) -> str:
    """``""`` for a bag every reader opens; else why it is not whole (then it reads sequentially)."""
    path = Path(path)
    try:
        storage, file = _storage_file(path)
    except RecordingError as exc:
        return str(exc)
    if not (path / "metadata.yaml").is_file():
        return "it has no metadata.yaml (the recorder did not start or stop cleanly)"
    if storage == "mcap" and not mcap_finished(file):
        return "its MCAP file was not closed (the recorder was killed, crashed or hit a write error)"
    return ""


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Decoded messages of a rosbag2 bag (MCAP or sqlite3), in log-time order.

    A bag whose MCAP file was not closed (``kill -9``, a power cut) is read sequentially
    instead, chunk by chunk in file (receive) order, as far as its records are complete;
    :func:`reindex` repairs it for every other reader.
    """
    from rosbags.highlevel import AnyReader

    path = Path(path)
    if not path.is_dir():
        raise RecordingError(f"bag not found: {path}" if not path.exists() else f"{path} is not a bag folder")
    store = typestore(interface_msg_dirs())
    wanted = set(topics) if topics is not None else None
    has_meta = (path / "metadata.yaml").is_file()
    try:
        storage, file = _storage_file(path)
    except RecordingError:
        if not has_meta:
            raise RecordingError(f"{path} is not a rosbag2 bag (no metadata.yaml)") from None
        storage, file = "", None
    if file is not None and storage == "mcap" and (not has_meta or not mcap_finished(file)):
        yield from _read_unfinished_mcap(file, wanted, store)
        return
    if not has_meta:
        raise RecordingError(f"{path} has no metadata.yaml: repair it with `recorder --reindex {path}`")
    try:
        with AnyReader([path], default_typestore=store) as reader:
            conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
            if wanted is not None and not conns:
                return  # rosbags reads every connection when given none: none of the topics asked for is here
            for conn, t, raw in reader.messages(connections=conns):
                yield BagMessage(conn.topic, conn.msgtype, t, reader.deserialize(raw, conn.msgtype))
    except RecordingError:
        raise
    except Exception as exc:
        first = next((x.strip() for x in str(exc).splitlines() if x.strip()), type(exc).__name__)
        raise RecordingError(f"cannot read bag {path}: {first}") from None


def _read_unfinished_mcap(file: Path, wanted: set[str] | None, store: Any) -> Iterator[BagMessage]:
    """The messages of an MCAP file that was never closed, as mcap's ``StreamReader`` reads them: chunk
    by chunk in file order, up to the first chunk that is cut (none of whose messages is complete)."""
    from mcap.records import Channel, Message, Schema

    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, int]] = {}
    try:
        f = open(file, "rb")  # noqa: SIM115 - closed below, also when the caller stops early
    except OSError as exc:
        raise RecordingError(f"cannot read {file}: {exc.strerror or exc}") from None
    try:
        for _end, rec in _records(f, emit_chunks=False):
            if isinstance(rec, Schema):
                schemas[rec.id] = rec.name
            elif isinstance(rec, Channel):
                channels[rec.id] = (rec.topic, rec.schema_id)
            elif isinstance(rec, Message):
                topic, sid = channels.get(rec.channel_id, ("", -1))
                name = schemas.get(sid)
                if name is None or (wanted is not None and topic not in wanted):
                    continue
                try:
                    msg = store.deserialize_cdr(rec.data, name)
                except Exception as exc:
                    raise RecordingError(f"cannot decode a {name} message on {topic} in {file}: {exc}") from None
                yield BagMessage(topic, name, rec.log_time, msg)
    except _Cut:
        return
    finally:
        f.close()
