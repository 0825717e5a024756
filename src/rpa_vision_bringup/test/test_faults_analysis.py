"""Issue 9: analyze_flight's user mistakes end in one readable line and exit 2, and it says what it skipped."""

import json
import shutil

from rpa_vision_bringup import analysis as an
from rpa_vision_bringup.analyze_cli import main as analyze_main
from rpa_vision_bringup.recording import BagWriter


def _pose(store, t, z):
    m = store.types
    stamp = m["builtin_interfaces/msg/Time"](sec=int(t), nanosec=round((t % 1) * 1e9))
    header = m["std_msgs/msg/Header"](stamp=stamp, frame_id="camera_optical_frame")
    pose = m["geometry_msgs/msg/Pose"](position=m["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=z),
                                       orientation=m["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
    return store.serialize_cdr(m["geometry_msgs/msg/PoseStamped"](header=header, pose=pose),
                               "geometry_msgs/msg/PoseStamped")


def _bag(path, topics=(an.VPS_POSE, an.GROUND_TRUTH), n=30, close=True):
    w = BagWriter(path, flush_period_s=60.0)
    for topic in topics:
        w.add_topic(topic, "geometry_msgs/msg/PoseStamped")
    for i in range(n):
        for topic in topics:
            w.write(topic, 10**9 + i * 33_000_000, _pose(w.store, 50.0 + i / 30.0, 1.0 + i / n))
    if close:
        w.close()
    return w


def _one_line_error(capsys):
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_out_that_is_a_file_is_one_line_and_exit_2(tmp_path, capsys):
    _bag(tmp_path / "flight")
    out = tmp_path / "report.txt"
    out.write_text("keep me")
    assert analyze_main([str(tmp_path / "flight"), "--out", str(out)]) == 2
    line = _one_line_error(capsys)
    assert line.startswith("analyze_flight: error:") and "report.txt" in line and "not a folder" in line
    assert out.read_text() == "keep me"


def test_accuracy_skipped_for_a_missing_topic_is_said(tmp_path, capsys):
    _bag(tmp_path / "flight", topics=(an.VPS_POSE,))
    out = tmp_path / "ana"
    assert analyze_main([str(tmp_path / "flight"), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert f"accuracy skipped: no messages on {an.GROUND_TRUTH}" in text, text
    rep = json.loads((out / "report.json").read_text())
    assert "accuracy" not in rep and an.GROUND_TRUTH in rep["accuracy_skipped"]


def test_missing_and_unreadable_bags_are_one_line_and_exit_2(tmp_path, capsys):
    assert analyze_main([str(tmp_path / "nope")]) == 2
    assert "bag not found" in _one_line_error(capsys)
    (tmp_path / "file.mcap").write_bytes(b"junk")
    assert analyze_main([str(tmp_path / "file.mcap")]) == 2
    assert "not a bag folder" in _one_line_error(capsys)
    bad = tmp_path / "bad"
    _bag(bad)
    (bad / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: [")
    assert analyze_main([str(bad), "--out", str(tmp_path / "o1")]) == 2
    assert "analyze_flight: error:" in _one_line_error(capsys)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert analyze_main([str(empty), "--out", str(tmp_path / "o2")]) == 2
    assert "analyze_flight: error:" in _one_line_error(capsys)


def test_a_bag_of_a_killed_recorder_is_analysed_with_a_note(tmp_path, capsys):
    w = _bag(tmp_path / "flight", close=False)
    w.flush()
    # What a kill -9 leaves: the file as flushed, no summary. Copy it while the writer still holds it.
    from rpa_common.testing import wait_for

    assert wait_for(lambda: w.flushed_messages == 60, 10)
    crashed = tmp_path / "crashed"
    shutil.copytree(tmp_path / "flight", crashed)
    w.close()
    out = tmp_path / "ana"
    assert analyze_main([str(crashed), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "note: its MCAP file was not closed" in text and "recorder --reindex" in text
    assert json.loads((out / "report.json").read_text())["accuracy"]["matched"] == 30
