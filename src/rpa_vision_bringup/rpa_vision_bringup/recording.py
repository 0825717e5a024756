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
"""

from __future__ import annotations

import contextlib
import os
import queue
import sqlite3
import struct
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
        "custom_data": None, "ros_distro": "rosbags"}}


def write_metadata(bag: Path, meta: dict, fsync: bool = False) -> None:
    """Replace ``bag/metadata.yaml`` atomically (tmp + os.replace): a reader sees the old or the new one."""
    tmp = bag / "metadata.yaml.tmp"
    with open(tmp, "w", encoding="utf8") as f:
        f.write(_dump_yaml(meta))
        if fsync:
            f.flush()
            os.fsync(f.fileno())
    os.replace(tmp, bag / "metadata.yaml")


# --------------------------------------------------------------------------- MCAP records
# MCAP (https://mcap.dev/spec): magic, then records of opcode u8 + length u64 + body.

MCAP_MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
_OP_CHUNK, _OP_MSG_INDEX, _OP_CHUNK_INDEX, _OP_STATS = 0x06, 0x07, 0x08, 0x0B
_OP_METADATA, _OP_METADATA_INDEX, _OP_SUMMARY_OFFSET, _OP_DATA_END = 0x0C, 0x0D, 0x0E, 0x0F


def _u16(v: int) -> bytes:
    return struct.pack("<H", v)


def _u32(v: int) -> bytes:
    return struct.pack("<I", v)


def _u64(v: int) -> bytes:
    return struct.pack("<Q", v)


def _str(s: str) -> bytes:
    b = s.encode()
    return _u32(len(b)) + b


def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _read_str(buf: bytes, o: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, o)
    return bytes(buf[o + 4:o + 4 + n]).decode(), o + 4 + n


def _read_map(buf: bytes, o: int) -> tuple[dict[str, str], int]:
    (n,) = struct.unpack_from("<I", buf, o)
    end, o, out = o + 4 + n, o + 4, {}
    while o < end:
        k, o = _read_str(buf, o)
        v, o = _read_str(buf, o)
        out[k] = v
    return out, end


@dataclass
class _Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class _Channel:
    id: int
    schema_id: int
    topic: str
    encoding: str
    metadata: dict[str, str]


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
    schemas: dict[int, _Schema]
    channels: dict[int, _Channel]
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


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        try:
            from compression import zstd  # type: ignore[import-not-found]
        except ImportError:
            from backports import zstd  # type: ignore[import-not-found,no-redef]
        return zstd.decompress(data)
    if compression == "lz4":
        from lz4.frame import decompress

        return decompress(data)
    raise RecordingError(f"unsupported MCAP chunk compression '{compression}'")


def _inner_records(raw: bytes) -> Iterator[tuple[int, int, memoryview]]:
    view, pos, n = memoryview(raw), 0, len(raw)
    while pos + 9 <= n:
        op, ln = struct.unpack_from("<BQ", raw, pos)
        end = pos + 9 + ln
        if end > n:
            return
        yield op, pos, view[pos + 9:end]
        pos = end


def _parse_schema(b: bytes) -> _Schema:
    (sid,) = struct.unpack_from("<H", b, 0)
    name, o = _read_str(b, 2)
    enc, o = _read_str(b, o)
    (n,) = struct.unpack_from("<I", b, o)
    return _Schema(sid, name, enc, bytes(b[o + 4:o + 4 + n]))


def _parse_channel(b: bytes) -> _Channel:
    cid, sid = struct.unpack_from("<HH", b, 0)
    topic, o = _read_str(b, 4)
    enc, o = _read_str(b, o)
    meta, _ = _read_map(b, o)
    return _Channel(cid, sid, topic, enc, meta)


def _read_chunk_body(body: bytes) -> tuple[int, int, int, str, int, bytes]:
    t0, t1, usize, _crc = struct.unpack_from("<QQQI", body, 0)
    comp, o = _read_str(body, 28)
    (rlen,) = struct.unpack_from("<Q", body, o)
    return t0, t1, usize, comp, rlen, _decompress(bytes(body[o + 8:o + 8 + rlen]), comp, usize)


def _add_definition(op: int, body: bytes | memoryview, schemas: dict[int, _Schema],
                    channels: dict[int, _Channel]) -> None:
    """Keep a schema or channel record (top level or inside a chunk); ignore anything else."""
    if op == _OP_SCHEMA:
        s = _parse_schema(body)
        schemas[s.id] = s
    elif op == _OP_CHANNEL:
        c = _parse_channel(body)
        channels[c.id] = c


def _index_chunk(pos: int, end: int, chunk_body: tuple[int, int, int, str, int, bytes],
                 schemas: dict[int, _Schema], channels: dict[int, _Channel]) -> _Chunk:
    """A decoded chunk's message index; the schemas and channels inside it go to the tables."""
    t0, t1, usize, comp, rlen, raw = chunk_body
    index: dict[int, list[tuple[int, int]]] = defaultdict(list)
    for iop, ipos, ib in _inner_records(raw):
        if iop == _OP_MESSAGE:
            cid, _seq, log_time = struct.unpack_from("<HIQ", ib, 0)
            index[cid].append((log_time, ipos))
        else:
            _add_definition(iop, ib, schemas, channels)
    return _Chunk(pos, end - pos, t0, t1, comp, rlen, usize, dict(index), index_end=end)


def _ends_in_footer(f: Any, size: int) -> bool:
    """Whether the open MCAP file ``f`` of ``size`` bytes ends in a footer and the magic."""
    if size < 8 + 37:
        return False
    f.seek(size - 37)
    tail = f.read(37)
    return tail[-8:] == MCAP_MAGIC and tail[0] == _OP_FOOTER


_SCANNED_OPS = (_OP_HEADER, _OP_CHUNK, _OP_MSG_INDEX, _OP_SCHEMA, _OP_CHANNEL)


def scan_mcap(path: Path) -> McapScan:
    """Read an MCAP file record by record, as far as its records are complete.

    Works on a file cut anywhere (a killed recorder, a power cut): it stops at the first
    incomplete or undecodable record and says why in ``stopped``.
    """
    path = Path(path)
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if f.read(8) != MCAP_MAGIC:
            raise RecordingError(f"{path} is not an MCAP file" + (" (it is empty)" if size == 0 else ""))
        schemas: dict[int, _Schema] = {}
        channels: dict[int, _Channel] = {}
        chunks: list[_Chunk] = []
        pos, header_end, data_end, stopped = 8, 8, None, ""
        while True:
            if pos + 9 > size:
                stopped = "" if pos == size else f"incomplete record at byte {pos}"
                break
            f.seek(pos)
            op, ln = struct.unpack("<BQ", f.read(9))
            end = pos + 9 + ln
            if end > size:
                stopped = f"incomplete record at byte {pos} (file cut)"
                break
            if op == _OP_DATA_END:
                data_end = pos
                break
            if op == _OP_FOOTER:
                break
            body = f.read(ln) if op in _SCANNED_OPS else b""
            if op == _OP_HEADER:
                header_end = end
            elif op == _OP_CHUNK:
                try:
                    chunk_body = _read_chunk_body(body)
                except Exception as exc:
                    stopped = f"undecodable chunk at byte {pos}: {exc}"
                    break
                chunks.append(_index_chunk(pos, end, chunk_body, schemas, channels))
            elif op == _OP_MSG_INDEX and chunks:
                (cid,) = struct.unpack_from("<H", body, 0)
                chunks[-1].index_offsets[cid] = pos
                chunks[-1].index_end = end
            else:
                _add_definition(op, body, schemas, channels)
            pos = end
        finished = data_end is not None and _ends_in_footer(f, size)
    return McapScan(size, header_end, schemas, channels, chunks, finished, stopped, pos)


def mcap_finished(path: Path) -> bool:
    """Whether an MCAP file ends in a footer (cheap: reads its last 37 bytes)."""
    try:
        with open(path, "rb") as f:
            return _ends_in_footer(f, os.fstat(f.fileno()).st_size)
    except OSError:
        return False


def _finish_mcap(path: Path, scan: McapScan, serialized_metadata: str) -> None:
    """Cut ``path`` after its last complete chunk and append message indexes, summary and footer.

    In place, so it needs only a few kB of free space (a full disk). Earlier chunks keep
    their message indexes; the last one's are written anew (they may have been cut).
    """
    last = scan.chunks[-1] if scan.chunks else None
    cut = last.start + last.length if last else scan.header_end
    out = BytesIO()
    if scan.header_end <= 8:  # cut inside the header record: write it again
        out.write(_record(_OP_HEADER, _str("ros2") + _str("rpa_vision_bringup reindex")))
    if last is not None:
        last.index_offsets = {}
        for cid, entries in sorted(last.index.items()):
            last.index_offsets[cid] = cut + out.tell()
            out.write(_record(_OP_MSG_INDEX, _u16(cid) + _u32(16 * len(entries))
                              + b"".join(_u64(t) + _u64(o) for t, o in entries)))
        last.index_end = cut + out.tell()
    meta_start = cut + out.tell()
    out.write(_record(_OP_METADATA, _str("rosbag2") + _map({"serialized_metadata": serialized_metadata})))
    meta_end = cut + out.tell()
    out.write(_record(_OP_DATA_END, _u32(0)))
    schema_start = cut + out.tell()
    for s in sorted(scan.schemas.values(), key=lambda s: s.id):
        out.write(_record(_OP_SCHEMA, _u16(s.id) + _str(s.name) + _str(s.encoding) + _u32(len(s.data)) + s.data))
    channel_start = cut + out.tell()
    for c in sorted(scan.channels.values(), key=lambda c: c.id):
        out.write(_record(_OP_CHANNEL, _u16(c.id) + _u16(c.schema_id) + _str(c.topic) + _str(c.encoding)
                          + _map(c.metadata)))
    chunk_index_start = cut + out.tell()
    for c in scan.chunks:
        offsets = b"".join(_u16(cid) + _u64(off) for cid, off in sorted(c.index_offsets.items()))
        out.write(_record(_OP_CHUNK_INDEX, _u64(c.t0) + _u64(c.t1) + _u64(c.start) + _u64(c.length)
                          + _u32(len(offsets)) + offsets + _u64(c.index_end - c.start - c.length)
                          + _str(c.compression) + _u64(c.compressed_size) + _u64(c.uncompressed_size)))
    meta_index_start = cut + out.tell()
    out.write(_record(_OP_METADATA_INDEX, _u64(meta_start) + _u64(meta_end - meta_start) + _str("rosbag2")))
    stats_start = cut + out.tell()
    counts = scan.counts()
    with_msgs = [c for c in scan.chunks if any(c.index.values())]
    t0 = min((c.t0 for c in with_msgs), default=0)
    t1 = max((c.t1 for c in with_msgs), default=0)
    cstats = b"".join(_u16(cid) + _u64(n) for cid, n in sorted(counts.items()))
    out.write(_record(_OP_STATS, _u64(sum(counts.values())) + _u16(len(scan.schemas)) + _u32(len(scan.channels))
                      + _u32(0) + _u32(1) + _u32(len(scan.chunks)) + _u64(t0) + _u64(t1)
                      + _u32(len(cstats)) + cstats))
    summary_offset_start = cut + out.tell()
    groups = ((_OP_SCHEMA, schema_start, channel_start), (_OP_CHANNEL, channel_start, chunk_index_start),
              (_OP_CHUNK_INDEX, chunk_index_start, meta_index_start),
              (_OP_METADATA_INDEX, meta_index_start, stats_start), (_OP_STATS, stats_start, summary_offset_start))
    for op, a, b in groups:
        if b > a:
            out.write(_record(_OP_SUMMARY_OFFSET, bytes([op]) + _u64(a) + _u64(b - a)))
    out.write(_record(_OP_FOOTER, _u64(schema_start) + _u64(summary_offset_start) + _u32(0)))
    out.write(MCAP_MAGIC)
    data = out.getvalue()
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


def _map(d: dict[str, str]) -> bytes:
    body = b"".join(_str(k) + _str(v) for k, v in d.items())
    return _u32(len(body)) + body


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
                              c.metadata.get("offered_qos_profiles", ""), digests.get(c.topic, ""), c.encoding))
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
            for conn, t, raw in reader.messages(connections=conns):
                yield BagMessage(conn.topic, conn.msgtype, t, reader.deserialize(raw, conn.msgtype))
    except RecordingError:
        raise
    except Exception as exc:
        first = next((x.strip() for x in str(exc).splitlines() if x.strip()), type(exc).__name__)
        raise RecordingError(f"cannot read bag {path}: {first}") from None


def _read_unfinished_mcap(file: Path, wanted: set[str] | None, store: Any) -> Iterator[BagMessage]:
    try:
        scan = scan_mcap(file)
    except OSError as exc:
        raise RecordingError(f"cannot read {file}: {exc.strerror or exc}") from None
    with open(file, "rb") as f:
        for chunk in scan.chunks:
            if not any(chunk.index.values()):
                continue
            f.seek(chunk.start + 9)
            *_, raw = _read_chunk_body(f.read(chunk.length - 9))
            for op, _pos, rec in _inner_records(raw):
                if op != _OP_MESSAGE:
                    continue
                cid, _seq, log_time = struct.unpack_from("<HIQ", rec, 0)
                ch = scan.channels.get(cid)
                schema = scan.schemas.get(ch.schema_id) if ch else None
                if ch is None or schema is None or (wanted is not None and ch.topic not in wanted):
                    continue
                try:
                    msg = store.deserialize_cdr(bytes(rec[22:]), schema.name)
                except Exception as exc:
                    raise RecordingError(f"cannot decode a {schema.name} message on {ch.topic} in {file}: "
                                         f"{exc}") from None
                yield BagMessage(ch.topic, schema.name, log_time, msg)
