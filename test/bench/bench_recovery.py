"""kill -9 recovery of an MCAP bag: ``reindex`` through the mcap library against the hand-written one
it replaced, and against rewriting the bag with mcap's ``Writer`` (what the library alone offers).

A child process records images (640x360 mono8, 30 per second of stamps) and poses with the suite's
``BagWriter`` (flush every 0.2 s) and SIGKILLs itself part-way through a chunk: the file is what a
killed recorder leaves (no summary, a cut last chunk). Each method then repairs its own copy of it:

- ``reindex`` (this tree): mcap's ``StreamReader`` and records, summary appended in place;
- ``reindex`` of commit e6ed871 (the hand-written MCAP parser and serialiser), loaded from git;
- ``mcap.Writer`` rewrite: every message read with ``StreamReader`` and written to a new file,
  then moved over the old one (needs the bag's size again in free space).

Each repaired bag is read back with rosbags' ``AnyReader`` (an independent reader) to count the
messages it holds. Prints a table (median of the repeats) and writes bench_results/recovery.json.
``--quick``: a smaller bag, 3 repeats.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "bench_results" / "recovery.json"
BASELINE_COMMIT = "e6ed871"
MODULE = "src/rpa_vision_bringup/rpa_vision_bringup/recording.py"

CHILD = r"""
import os, signal, sys, time
import numpy as np
from rosbags.typesys import Stores, get_typestore
from rpa_vision_bringup.recording import BagWriter
bag, frames = sys.argv[1], int(sys.argv[2])
store = get_typestore(Stores.ROS2_JAZZY)
T = store.types
w = BagWriter(bag, flush_period_s=0.2, fsync=False, queue_size=4096)
w.add_topic("/camera/image_raw", "sensor_msgs/msg/Image")
w.add_topic("/vps/target/pose", "geometry_msgs/msg/PoseStamped")
rng = np.random.default_rng(0)
img = rng.integers(0, 256, 640 * 360, dtype=np.uint8)
for i in range(frames):
    t = 1_765_000_000_000_000_000 + i * 33_333_333
    stamp = T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
    hdr = T["std_msgs/msg/Header"](stamp=stamp, frame_id="camera_optical_frame")
    im = T["sensor_msgs/msg/Image"](header=hdr, height=360, width=640, encoding="mono8", is_bigendian=0,
                                     step=640, data=np.roll(img, i))
    w.write("/camera/image_raw", t, store.serialize_cdr(im, "sensor_msgs/msg/Image"))
    pose = T["geometry_msgs/msg/PoseStamped"](header=hdr, pose=T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=1.5),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
    w.write("/vps/target/pose", t, store.serialize_cdr(pose, "geometry_msgs/msg/PoseStamped"))
    time.sleep(0.002)
while w.flushed_messages < 2 * frames - 40:
    time.sleep(0.01)
os.kill(os.getpid(), signal.SIGKILL)
"""


def _load_baseline() -> object:
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{BASELINE_COMMIT}:{MODULE}"], capture_output=True,
                         text=True, check=True).stdout
    path = Path(tempfile.mkdtemp()) / "recording_e6ed871.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("recording_e6ed871", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def _rewrite_with_mcap_writer(bag: Path) -> None:
    """The library's own way: read every complete message, write a new file with mcap's Writer."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import CompressionType, Writer

    from rpa_vision_bringup.recording import _dump_yaml, _load_yaml

    src = next(bag.glob("*.mcap"))
    tmp = src.with_suffix(".mcap.tmp")
    meta = _load_yaml((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    with open(src, "rb") as f, open(tmp, "wb") as out:
        w = Writer(out, compression=CompressionType.NONE)
        w.start(profile="ros2", library="bench")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        count = 0
        try:
            for rec in StreamReader(f, record_size_limit=None).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                elif isinstance(rec, Channel):
                    channels[rec.id] = w.register_channel(rec.topic, rec.message_encoding, schemas[rec.schema_id],
                                                          rec.metadata)
                elif isinstance(rec, Message):
                    w.add_message(channels[rec.channel_id], rec.log_time, rec.data, rec.publish_time, rec.sequence)
                    count += 1
        except Exception:  # the cut: everything before it is in
            pass
        meta["message_count"] = count
        w.add_metadata("rosbag2", {"serialized_metadata": _dump_yaml(meta).strip()})
        w.finish()
        out.flush()
        os.fsync(out.fileno())
    os.replace(tmp, src)


def _read_back(bag: Path) -> int:
    from rosbags.highlevel import AnyReader

    from rpa_vision_bringup.recording import reindex

    if not (bag / "metadata.yaml").is_file():
        reindex(bag)
    with AnyReader([bag]) as r:
        return sum(1 for _ in r.messages())


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="a smaller bag, 3 repeats")
    a = p.parse_args()
    frames, repeats = (150, 3) if a.quick else (600, 5)
    from rpa_vision_bringup import recording

    baseline = _load_baseline()
    work = Path(tempfile.mkdtemp(prefix="rpa_bench_recovery_"))
    try:
        killed = work / "killed"
        proc = subprocess.run([sys.executable, "-c", CHILD, str(killed), str(frames)], capture_output=True, text=True,
                              timeout=600)
        assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
        file = next(killed.glob("*.mcap"))
        size = file.stat().st_size
        methods = {
            "reindex, mcap library (this tree)": recording.reindex,
            f"reindex, hand-written ({BASELINE_COMMIT})": baseline.reindex,
            "rewrite with mcap.Writer": _rewrite_with_mcap_writer,
        }
        res: dict[str, dict] = {}
        for name, fn in methods.items():
            times, kept, sizes = [], set(), set()
            for i in range(repeats):
                copy = work / f"copy{i}"
                shutil.copytree(killed, copy)
                t0 = time.perf_counter()
                fn(copy)
                times.append(time.perf_counter() - t0)
                sizes.add(next(copy.glob("*.mcap")).stat().st_size)
                kept.add(_read_back(copy))
                shutil.rmtree(copy)
            res[name] = {"median_s": statistics.median(times), "times_s": times, "messages_kept": sorted(kept),
                         "repaired_bytes": sorted(sizes)}
    finally:
        shutil.rmtree(work, ignore_errors=True)
    base = res[f"reindex, hand-written ({BASELINE_COMMIT})"]["median_s"]
    print(f"killed bag: {size / 1e6:.1f} MB, {2 * frames} messages written before the kill, {repeats} repeats each")
    print(f"{'method':40s} {'median s':>9s} {'vs hand':>8s} {'kept msgs':>10s} {'bytes after':>12s}")
    for name, r in res.items():
        kept = ",".join(map(str, r["messages_kept"]))
        print(f"{name:40s} {r['median_s']:9.4f} {r['median_s'] / base:8.2f} {kept:>10s}"
              f" {','.join(map(str, r['repaired_bytes'])):>12s}")
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(json.dumps({"bag_bytes": size, "written": 2 * frames, "repeats": repeats, "methods": res},
                              indent=1))
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
