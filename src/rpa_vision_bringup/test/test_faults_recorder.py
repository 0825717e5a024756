"""Issue 9, recorder: crash-safe bags, write errors, topics known up front, a writer thread that never dies silently."""

import os
import re
import shutil
import signal
import subprocess
import threading
import time

import pytest
import yaml
from rpa_common.testing import node_process, resolve, ros_context, wait_for, watch_diagnostics

from rpa_vision_bringup.recorder_node import recording_topics
from rpa_vision_bringup.recording import BagWriter, read_bag, reindex, scan_mcap

pytestmark = pytest.mark.ros


def _meta(bag):
    return yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def _rosbags_read(bag):
    from rosbags.highlevel import AnyReader

    from rpa_vision_bringup.recording import interface_msg_dirs, typestore

    with AnyReader([bag], default_typestore=typestore(interface_msg_dirs())) as r:
        return [(c.topic, t, r.deserialize(raw, c.msgtype)) for c, t, raw in r.messages()]


def _string_writer(path, **kw):
    w = BagWriter(path, **kw)
    cls = w.store.types["std_msgs/msg/String"]
    return w, (lambda text: w.store.serialize_cdr(cls(data=text), "std_msgs/msg/String"))


def test_kill_9_leaves_a_readable_bag_that_lost_at_most_the_last_second(tmp_path):
    from geometry_msgs.msg import PoseStamped
    from rpa_common.qos import RELIABLE_QOS

    bag = tmp_path / "flight"
    sent = []  # (monotonic time, index)
    with ros_context("crash_src") as node:
        diag = watch_diagnostics(node, "recorder: recorder")
        pub = node.create_publisher(PoseStamped, "vps/target/pose", RELIABLE_QOS)
        with node_process("rpa_vision_bringup", "recorder",
                          params={"output": str(bag), "topics": ["vps/target/pose"]}) as rec:
            assert wait_for(lambda: "/vps/target/pose" in recording_topics(diag) and pub.get_subscription_count() > 0,
                            20), (diag, rec.output_lines)
            t_end = time.monotonic() + 3.5
            i = 0
            while time.monotonic() < t_end:
                p = PoseStamped()
                p.header.stamp.sec = i
                pub.publish(p)
                sent.append((time.monotonic(), i))
                i += 1
                time.sleep(0.02)
            rec.send_signal(signal.SIGKILL)
            t_kill = time.monotonic()
            rec.wait(10)
    assert rec.returncode == -signal.SIGKILL
    # Readable as it is (sequentially), and its metadata.yaml exists and is current.
    got = [m.msg.header.stamp.sec for m in read_bag(bag)]
    assert got == list(range(len(got))), "the bag holds a prefix of what was published, in order"
    lost_s = t_kill - next(t for t, k in sent if k == len(got)) if len(got) < len(sent) else 0.0
    print(f"kill -9: {len(got)}/{len(sent)} poses kept, lost the last {lost_s:.2f} s")
    assert lost_s <= 1.6, f"lost {lost_s:.2f} s of poses"
    assert _meta(bag)["message_count"] >= len(got) - 60  # at most ~one flush behind
    # Repaired for every reader: rosbags opens it and the metadata counts what it holds.
    rep = reindex(bag)
    assert rep.repaired and rep.messages == len(got)
    assert [m.header.stamp.sec for _, _, m in _rosbags_read(bag)] == got
    meta = _meta(bag)
    assert meta["message_count"] == len(got)
    assert meta["topics_with_message_count"][0]["topic_metadata"]["type"] == "geometry_msgs/msg/PoseStamped"
    assert meta["topics_with_message_count"][0]["message_count"] == len(got)


def test_a_bag_cut_at_any_byte_reads_and_reindexes_to_a_prefix(tmp_path):
    w, cdr = _string_writer(tmp_path / "b", flush_period_s=3600.0)
    w.add_topic("/a", "std_msgs/msg/String")
    w.add_topic("/b", "std_msgs/msg/String")
    for i in range(40):
        w.write("/a" if i % 3 else "/b", 1000 + i, cdr(f"{i:03d}" * (1 + i % 7)))
        if i % 8 == 7:
            w.flush()
    w.flush()
    assert wait_for(lambda: w.flushed_messages == 40, 10)
    snapshot = (tmp_path / "b" / "b.mcap").read_bytes()
    w.close()
    scan = scan_mcap(tmp_path / "b" / "b.mcap")
    assert scan.finished and scan.message_count == 40 and len(scan.chunks) == 5
    boundaries = {c.start for c in scan.chunks} | {c.start + c.length for c in scan.chunks}
    cuts = sorted({n for b in boundaries for n in (b - 1, b, b + 1)} | set(range(0, len(snapshot) + 1, 97))
                  | {len(snapshot)})
    for cut in cuts:
        bag = tmp_path / f"cut{cut}"
        bag.mkdir()
        (bag / "b.mcap").write_bytes(snapshot[:cut])
        if cut < 8:
            continue  # not even the magic: nothing to read
        complete = sum(1 for c in scan.chunks if c.start + c.length <= cut for e in c.index.values() for _ in e)
        seq = [int(m.msg.data[:3]) for m in read_bag(bag)]
        assert seq == list(range(complete)), cut
        assert reindex(bag).messages == complete
        assert [int(m.data[:3]) for _, _, m in _rosbags_read(bag)] == list(range(complete)), cut
        assert _meta(bag)["message_count"] == complete
        shutil.rmtree(bag)


def test_sqlite3_commits_every_flush(tmp_path):
    w, cdr = _string_writer(tmp_path / "s", storage="sqlite3", flush_period_s=0.1)
    w.add_topic("/n", "std_msgs/msg/String")
    for i in range(10):
        w.write("/n", 1000 + i, cdr(str(i)))
    assert wait_for(lambda: w.flushed_messages == 10, 10)
    shutil.copytree(tmp_path / "s", tmp_path / "crashed")  # the files as a kill -9 would leave them
    w.close()
    assert [m.data for _, _, m in _rosbags_read(tmp_path / "crashed")] == [str(i) for i in range(10)]
    assert _meta(tmp_path / "crashed")["message_count"] == 10
    assert reindex(tmp_path / "crashed").messages == 10


def test_a_full_disk_is_an_error_at_once_and_the_recorder_stops_with_what_it_has(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rpa_common.qos import RELIABLE_QOS
    from std_msgs.msg import String

    bag = tmp_path / "full"
    # A full disk, reproduced: files may not grow past 300 kB (ulimit -f, in KiB), and SIGXFSZ is
    # ignored so that a write past it fails with EFBIG, as a write on a full disk fails with ENOSPC.
    cmd = (f"ulimit -f 293 && trap '' XFSZ && exec {resolve('rpa_vision_bringup', 'recorder')} --ros-args "
           f"-p output:={bag} -p 'topics:=[big,/diagnostics]' -p \"topic_types:=['big:std_msgs/msg/String']\" "
           "-p flush_period_s:=0.2")
    proc = subprocess.Popen(["bash", "-c", cmd], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    errors = []
    try:
        with ros_context("full_src") as node:
            node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: errors.extend(
                s for s in m.status if s.name.startswith("recorder") and s.level == DiagnosticStatus.ERROR),
                RELIABLE_QOS)
            pub = node.create_publisher(String, "big", RELIABLE_QOS)
            assert wait_for(lambda: pub.get_subscription_count() > 0, 20)
            t0 = time.monotonic()
            i = 0
            while proc.poll() is None and time.monotonic() - t0 < 30:
                pub.publish(String(data=f"{i:06d}" + "x" * 5000))
                i += 1
                time.sleep(0.01)
            assert wait_for(lambda: proc.poll() is not None, 20)
            assert wait_for(lambda: errors, 5), "no ERROR on /diagnostics"
    finally:
        if proc.poll() is None:
            proc.kill()
        out, err = proc.communicate(timeout=10)
    assert proc.returncode == 1, out + err
    assert "Traceback" not in out + err, out + err
    assert "File too large" in errors[0].message
    assert "[ERROR]" in err and "writing bag" in err and "File too large" in err
    assert err.count("recorder: failed:") == 1
    assert "recorder: kept " in out
    kept = [int(m.msg.data[:6]) for m in read_bag(bag) if m.topic == "/big"]
    # Contiguous from where the recorder's best-effort reader had matched the publisher.
    assert len(kept) >= 10 and kept == list(range(kept[0], kept[0] + len(kept)))
    meta = _meta(bag)
    assert [t["message_count"] for t in meta["topics_with_message_count"] if t["topic_metadata"]["name"] == "/big"] \
        == [len(kept)]
    assert [int(m.data[:6]) for t, _, m in _rosbags_read(bag) if t == "/big"] == kept
    # Issue 22: one consistent summary. It said 42.4 MB written to a 40 MB filesystem, and "kept" 7 and 11.
    summary = next(ln for ln in out.splitlines() if ln.startswith("recorder: kept "))
    print(summary)
    m = re.match(r"recorder: kept (\d+) messages on (\d+) topics in .* \(([\d.]+) MB on disk; (\d+) received, "
                 r"(\d+) not kept\)", summary)
    assert m, summary
    n_kept, mb_on_disk, received, not_kept = int(m[1]), float(m[3]), int(m[4]), int(m[5])
    assert n_kept == len(list(read_bag(bag))) == meta["message_count"]       # what a reader finds
    per_topic = [int(x) for x in re.findall(r"^  \S+: (\d+) msgs kept", out, re.M)]
    assert sum(per_topic) == n_kept and len(per_topic) == int(m[2])
    assert mb_on_disk <= 0.31                                                # the 300 kB "disk"
    assert received == n_kept + not_kept and not_kept > 0
    assert not re.search(r"\d+ messages on disk are kept", err)             # no other count anywhere


def test_topics_with_known_types_are_recorded_from_their_first_message(tmp_path):
    from geometry_msgs.msg import PoseStamped
    from rpa_common.qos import RELIABLE_QOS, SENSOR_QOS
    from sensor_msgs.msg import CameraInfo

    bag = tmp_path / "early"
    # The defaults: the suite's topics come with their types, no parameters needed.
    with ros_context("early_src") as node, \
            node_process("rpa_vision_bringup", "recorder", params={"output": str(bag)}) as rec:
        diag = watch_diagnostics(node, "recorder: recorder")
        # Subscribed before any publisher exists: nothing to discover first.
        for topic in ("/vps/target/pose", "/camera/camera_info", "/camera/ground_truth/target_pose",
                      "/vps/status", "/vps/vehicle/pose_cov"):
            assert wait_for(lambda t=topic: node.count_subscribers(t) > 0, 20), (topic, rec.output_lines)
        pose_pub = node.create_publisher(PoseStamped, "vps/target/pose", RELIABLE_QOS)      # reliable
        info_pub = node.create_publisher(CameraInfo, "camera/camera_info", SENSOR_QOS)      # best effort
        # Matched both ways (the recorder's /diagnostics names a topic once its reader has the publisher),
        # then publish at once.
        assert wait_for(lambda: pose_pub.get_subscription_count() > 0 and info_pub.get_subscription_count() > 0
                        and recording_topics(diag) >= {"/vps/target/pose", "/camera/camera_info"}, 20), \
            (diag, rec.output_lines)
        for i in range(20):
            p = PoseStamped()
            p.header.stamp.sec = i
            pose_pub.publish(p)
            info = CameraInfo()
            info.header.stamp.sec = i
            info_pub.publish(info)
            time.sleep(0.01)

        def on_disk(topic):
            try:
                return next(t["message_count"] for t in _meta(bag)["topics_with_message_count"]
                            if t["topic_metadata"]["name"] == topic)
            except Exception:  # not written yet, or being replaced
                return 0

        assert wait_for(lambda: on_disk("/vps/target/pose") >= 20 and on_disk("/camera/camera_info") > 0, 10)
    assert rec.returncode == 0, "\n".join(rec.output_lines)
    msgs = list(read_bag(bag))
    assert [m.msg.header.stamp.sec for m in msgs if m.topic == "/vps/target/pose"] == list(range(20))
    assert [m.msg.header.stamp.sec for m in msgs if m.topic == "/camera/camera_info"][:1] == [0]


def test_topic_types_parameter_is_checked(tmp_path):
    with node_process("rpa_vision_bringup", "recorder",
                      params={"output": str(tmp_path / "x"), "topic_types": ["no_type_here"]}) as rec:
        assert wait_for(lambda: rec.poll() is not None, 20)
    assert rec.returncode == 2
    assert any("topic_types" in x and "no_type_here" in x for x in rec.output_lines), rec.output_lines


def test_an_unexpected_writer_thread_error_is_reported_and_the_writer_goes_on(tmp_path, monkeypatch):
    reports = []
    w, cdr = _string_writer(tmp_path / "w", flush_period_s=0.1, on_error=reports.append)
    w.add_topic("/n", "std_msgs/msg/String")
    real = w._apply
    calls = {"n": 0}

    def flaky(item):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("injected bug")
        real(item)

    monkeypatch.setattr(w, "_apply", flaky)
    for i in range(10):
        w.write("/n", 1000 + i, cdr(str(i)))
    assert wait_for(lambda: w.flushed_messages >= 9, 10), (reports, w.flushed_messages)
    w.close()
    assert w.error is None and w.thread_errors == 1
    assert any("injected bug" in r for r in reports), reports
    assert len(list(read_bag(tmp_path / "w"))) == 9  # one message lost to the bug, none after it


def test_diagnostics_warn_when_nothing_is_recorded(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rpa_common.qos import RELIABLE_QOS

    seen = []
    lock = threading.Lock()

    def on_diag(m):
        with lock:
            seen.extend((s.level, s.message) for s in m.status if s.name.startswith("recorder"))

    with ros_context("diag_src") as node:
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, RELIABLE_QOS)
        with node_process("rpa_vision_bringup", "recorder",
                          params={"output": str(tmp_path / "d"), "topics": ["nothing/here"],
                                  "topic_types": ["nothing/here:std_msgs/msg/String"], "no_data_warn_s": 1.0}):
            assert wait_for(lambda: any(lv == DiagnosticStatus.WARN and "no recorded messages" in msg
                                        for lv, msg in list(seen)), 20), seen
    assert os.path.isfile(tmp_path / "d" / "metadata.yaml")
