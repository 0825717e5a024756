"""Faults of camera_node (issue 9): a source event at a second severity must not kill the
capture, a folder with corrupt images goes on, a file/folder source can wait for its
subscriber so that no frame is lost to discovery, and a capture that cannot recover ends
the node with exit code 1 so that respawn acts."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rpa_common.qos import RELIABLE_QOS, SENSOR_QOS
from rpa_common.testing import node_process, ros_context, wait_for
from sensor_msgs.msg import CompressedImage, Image

from rpa_camera.camera_sources import CameraSource, Frame
from rpa_camera.image_codec import image_to_array

pytestmark = pytest.mark.ros

STATUS = "camera_node: camera"


class _ChattySource(CameraSource):
    """Each frame comes with an info, a warning and an error event from the capture thread, as
    a sim that falls behind or a stream that reconnects produces them."""

    kind = "chatty"

    def __init__(self, on_event) -> None:
        super().__init__(on_event=on_event)
        self.fps = 50.0
        self._stop = threading.Event()
        with self._lock:
            self.stats.connected = True

    def next_frame(self, timeout_s: float = 1.0) -> Frame | None:
        self._stop.wait(0.02)
        n = self._seq
        self.on_event("info", f"chatty: frame {n} ready")
        self.on_event("warning", f"chatty: frame {n} is a little late")
        self.on_event("error", f"chatty: frame {n} had a hiccup")
        return self._emit(np.full((8, 8), n % 256, np.uint8), 1_000_000_000 + n)

    def close(self) -> None:
        self._stop.set()


def test_events_at_three_severities_from_the_capture_thread_keep_frames_flowing(monkeypatch, tmp_path) -> None:
    """In process, with the real rclpy logger: the old single call site raised ``Logger severity
    cannot be changed between calls`` at the second severity, and every frame after it was lost."""
    import rclpy

    from rpa_camera import camera_node as cn

    folder = _grey_folder(tmp_path / "frames", 1)  # only so that source_kind() says "folder"
    monkeypatch.setattr(cn, "open_source", lambda cfg, on_event=None: _ChattySource(on_event))
    rclpy.init(args=["camera_node", "--ros-args", "-p", f"source:={folder}"])
    node = None
    try:
        node = cn.CameraNode()
        assert wait_for(lambda: node.diag.counters["frames"] >= 20, 15.0), dict(node.diag.counters)
        assert node.diag.counters["capture errors"] == 0
        assert node.diag.counters["capture thread errors"] == 0
        assert node.log.failures == 0 and not node.failed
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()


def test_ctrl_c_shuts_the_context_down_under_a_publishing_capture_and_nothing_is_an_error(monkeypatch, tmp_path):
    """Issue 22: a normal Ctrl-C logged ERROR "frame not published: ... context is invalid". rclpy's SIGINT
    handler shuts the context down before the node's close() stops the capture; here the same order, in
    process, with frames at 50 Hz: the capture ends quietly, nothing counted or logged as an error."""
    import rclpy

    from rpa_camera import camera_node as cn

    folder = _grey_folder(tmp_path / "frames", 1)
    monkeypatch.setattr(cn, "open_source", lambda cfg, on_event=None: _ChattySource(on_event))
    rclpy.init(args=["camera_node", "--ros-args", "-p", f"source:={folder}"])
    node = cn.CameraNode()
    try:
        assert wait_for(lambda: node.diag.counters["frames"] >= 10, 15.0), dict(node.diag.counters)
        errors: list[str] = []
        real_error = node.log.error
        node.log.error = lambda msg, *a, **k: (errors.append(msg), real_error(msg, *a, **k))
        rclpy.shutdown()                                # what the SIGINT handler does first
        time.sleep(0.5)                                 # ~25 frames' worth of publishing into a dead context
        assert node.diag.counters["publish errors"] == 0, dict(node.diag.counters)
        assert node.diag.counters["capture thread errors"] == 0, dict(node.diag.counters)
        assert errors == []
    finally:
        node.close()
        node.destroy_node()
        rclpy.try_shutdown()


# ---- through the node process ---------------------------------------------------------------------------
def _statuses(diags: list) -> list:
    return [s for d in diags for s in d.status if s.name == STATUS]


def _values(status) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def _grey_folder(folder: Path, n: int, corrupt: tuple[int, ...] = ()) -> Path:
    """Frame i is a uniform 16x12 image of grey 10*i+5, named f000.png ... (so order is visible)."""
    folder.mkdir()
    for i in range(n):
        path = folder / f"f{i:03d}.png"
        if i in corrupt:
            path.write_bytes(b"\x89PNG\r\n\x1a\n corrupt")
        else:
            cv2.imwrite(str(path), np.full((12, 16), 10 * i + 5, np.uint8))
    return folder


def _index(img: Image | CompressedImage) -> int:
    if isinstance(img, CompressedImage):  # a JPEG of a uniform grey decodes to within a level or two
        grey = cv2.imdecode(np.frombuffer(bytes(img.data), np.uint8), cv2.IMREAD_GRAYSCALE)
        return round((int(grey[0, 0]) - 5) / 10)
    return (int(image_to_array(img)[0, 0]) - 5) // 10


def test_folder_with_a_corrupt_image_keeps_publishing_with_no_logger_error(tmp_path: Path) -> None:
    folder = _grey_folder(tmp_path / "frames", 5, corrupt=(2,))
    images: list[Image] = []
    diags: list[DiagnosticArray] = []
    params = {"source": str(folder), "fps": 40.0, "encoding": "mono8", "loop": True}
    with ros_context("faults_camera_folder") as node:
        node.create_subscription(Image, "camera/image_raw", images.append, SENSOR_QOS)
        node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, RELIABLE_QOS)

        def passes_seen() -> int:
            return sum(1 for i in images if _index(i) == 4)

        with node_process("rpa_camera", "camera_node", params=params) as proc:
            out = lambda: "\n".join(proc.output_lines)  # noqa: E731
            # several passes: the corrupt image's warning, then the end-of-pass info, then more
            assert wait_for(lambda: passes_seen() >= 3 and len(_statuses(diags)) >= 2, 40.0), out()
            last = _values(_statuses(diags)[-1])
            assert int(last["read failures"]) >= 3
            assert last["capture errors"] == "0" and last["capture thread errors"] == "0"
            assert proc.poll() is None
    text = out()
    assert "Logger severity" not in text and "capture failed" not in text, text
    assert text.count("cannot read image f002.png") == 1, text  # logged once, though met at every pass
    assert {_index(i) for i in images} == {0, 1, 3, 4}


@pytest.mark.parametrize("topic", ["camera/image_raw", "camera/image_raw/compressed"])
def test_wait_for_subscribers_loses_no_frame_to_a_late_subscriber(tmp_path: Path, topic: str) -> None:
    """Any image topic counts: a recorder of only the compressed images is waited for too."""
    folder = _grey_folder(tmp_path / "frames", 12)
    images: list = []
    diags: list[DiagnosticArray] = []
    params = {"source": str(folder), "fps": 10.0, "encoding": "mono8", "loop": False, "wait_for_subscribers": 1}
    with ros_context("faults_camera_wait") as node:
        node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, RELIABLE_QOS)
        with node_process("rpa_camera", "camera_node", params=params) as proc:
            out = lambda: "\n".join(proc.output_lines)  # noqa: E731
            # the node is up and holding its first frame: only then does the subscriber start
            assert wait_for(lambda: any("waiting for 1 subscriber" in s.message for s in _statuses(diags)),
                            30.0), out()
            node.create_subscription(Image if topic == "camera/image_raw" else CompressedImage, topic,
                                     images.append, SENSOR_QOS)
            assert wait_for(lambda: len(images) >= 12, 30.0), out()
            assert wait_for(lambda: any(s.message.startswith("finished") for s in _statuses(diags)), 10.0), out()
            last = _values(_statuses(diags)[-1])
    assert [_index(i) for i in images] == list(range(12)), [_index(i) for i in images]  # frame 0 first
    assert last["published unmatched"] == "0" and last["drops"] == "0"


def test_without_waiting_frames_nobody_could_receive_are_counted(tmp_path: Path) -> None:
    folder = _grey_folder(tmp_path / "frames", 4)
    diags: list[DiagnosticArray] = []
    params = {"source": str(folder), "fps": 20.0, "encoding": "mono8", "loop": True}
    with ros_context("faults_camera_unmatched") as node:
        node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, RELIABLE_QOS)
        with node_process("rpa_camera", "camera_node", params=params) as proc:
            def unmatched() -> int:
                st = _statuses(diags)
                return int(_values(st[-1]).get("published unmatched", "0")) if st else 0

            assert wait_for(lambda: unmatched() >= 10, 30.0), "\n".join(proc.output_lines)
            st = _values(_statuses(diags)[-1])
            assert int(st["frames"]) >= int(st["published unmatched"]) >= 10


def test_capture_that_cannot_recover_exits_1_so_respawn_acts(tmp_path: Path) -> None:
    folder = _grey_folder(tmp_path / "frames", 3, corrupt=(0, 1, 2))  # nothing readable at all
    params = {"source": str(folder), "fps": 20.0, "capture_max_restarts": 2}
    with node_process("rpa_camera", "camera_node", params=params) as proc:
        assert wait_for(lambda: proc.poll() is not None, 40.0), "\n".join(proc.output_lines)
    text = "\n".join(proc.output_lines)
    assert proc.returncode == 1, text
    assert "no frame could be read" in text and "capture stopped" in text
    assert "Traceback" not in text and "Logger severity" not in text
    assert text.count("cannot read image f000.png") == 1, text  # once, though met at every restart
    assert "3 unreadable skipped: f000.png, f001.png, f002.png" in text  # every file named
