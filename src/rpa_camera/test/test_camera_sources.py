"""Camera sources against real inputs: OpenCV's tree.avi, a VideoWriter file, an image folder,
a live MJPEG-over-HTTP stream that goes away and comes back, missing devices, the sim."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from rpa_camera.camera_sources import (
    Backoff,
    CameraSource,
    DeviceSource,
    EndOfStream,
    ImageFolderSource,
    OutputFormat,
    StreamSource,
    VideoFileSource,
    source_kind,
)
from rpa_camera.errors import CameraSourceError

REPO = Path(__file__).resolve().parents[3]
TREE_AVI = REPO.parent / "shared" / "data" / "opencv_calib" / "samples_data" / "tree.avi"


class Events:
    def __init__(self) -> None:
        self.items: list[tuple[str, str]] = []

    def __call__(self, level: str, message: str) -> None:
        self.items.append((level, message))

    def at(self, level: str) -> list[str]:
        return [m for lv, m in self.items if lv == level]


def _drain(src: CameraSource, limit: int = 2000) -> tuple[list, str]:
    """All frames until EndOfStream (bounded, so a bug cannot hang the suite)."""
    frames = []
    for _ in range(limit):
        try:
            f = src.next_frame(1.0)
        except EndOfStream as exc:
            return frames, str(exc)
        if f is not None:
            frames.append(f)
    raise AssertionError(f"no end of stream after {limit} reads")


def _reference_decode(path: Path) -> tuple[list[np.ndarray], int]:
    """What plain OpenCV decodes of a file, and the frame count its header announces."""
    cap = cv2.VideoCapture(str(path))
    header = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    frames = []
    while len(frames) < 10_000:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    cap.release()
    return frames, header


# ---- the real video ---------------------------------------------------------------------------------
@pytest.mark.skipif(not TREE_AVI.is_file(), reason=f"shared test data absent: {TREE_AVI}")
def test_tree_avi_short_read_is_reported_and_ends() -> None:
    ref, header = _reference_decode(TREE_AVI)
    ev = Events()
    src = VideoFileSource(TREE_AVI, fps=1000, loop=False, on_event=ev)
    assert src.header_frames == header and src.header_fps == pytest.approx(15.0, abs=0.01)
    with src:
        frames, end = _drain(src)
    assert len(frames) == len(ref)
    np.testing.assert_array_equal(frames[0].image, ref[0])
    np.testing.assert_array_equal(frames[-1].image, ref[-1])
    assert frames[0].image.shape == (240, 320, 3)
    stats = src.snapshot()
    assert stats.frames == len(ref) and stats.header_frames == header
    if len(ref) < header:  # OpenCV 5.1 decodes 68 of the 444 frames: say so, with both numbers
        assert f"decoded {len(ref)} of the {header} frames" in end
        assert stats.read_failures == 1
        assert any(f"{len(ref)} of the {header}" in m for m in ev.at("warning"))
        assert "short read" in stats.last_error
    else:
        assert "short read" not in end


@pytest.mark.skipif(not TREE_AVI.is_file(), reason=f"shared test data absent: {TREE_AVI}")
def test_tree_avi_loops_after_its_short_read() -> None:
    ref, header = _reference_decode(TREE_AVI)
    n = len(ref)
    ev = Events()
    with VideoFileSource(TREE_AVI, fps=1000, loop=True, output=OutputFormat(160, 0, "mono8"), on_event=ev) as src:
        frames = [src.next_frame() for _ in range(2 * n + 5)]
    assert [f.index for f in frames] == list(range(n)) * 2 + list(range(5))
    assert frames[0].image.shape == (120, 160) and frames[0].encoding == "mono8"
    np.testing.assert_array_equal(frames[n].image, frames[0].image)  # the pass really restarted
    assert src.snapshot().loops == 2
    warnings = ev.at("warning")
    assert len(warnings) == (1 if n < header else 0)  # said once, not at every pass


# ---- a video written by OpenCV ----------------------------------------------------------------------
def _write_video(path: Path, n: int, size: tuple[int, int] = (64, 48), fps: float = 200.0) -> list[np.ndarray]:
    w, h = size
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    assert writer.isOpened()
    frames = []
    for i in range(n):
        img = np.zeros((h, w, 3), np.uint8)
        img[:, : (i + 1) * w // (n + 1)] = (40, 120 + 5 * i, 200)  # a bar that grows frame by frame
        writer.write(img)
        frames.append(img)
    writer.release()
    return frames


def test_video_writer_file_plays_in_order_at_its_header_rate(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    written = _write_video(path, 12)
    ev = Events()
    src = VideoFileSource(path, fps=0, loop=False, output=OutputFormat(32, 24, "rgb8"), on_event=ev)
    assert src.fps == pytest.approx(200.0) and src.header_frames == 12
    with src:
        frames, end = _drain(src)
    assert len(frames) == 12 and "end of video after 12 frames" in end and not ev.at("warning")
    for f, img in zip(frames, written, strict=True):
        assert f.image.shape == (24, 32, 3) and f.encoding == "rgb8"
        ref = cv2.cvtColor(cv2.resize(img, (32, 24), interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
        assert np.abs(f.image.astype(int) - ref).mean() < 6  # MJPEG is lossy
    bars = [int((f.image[:, :, 0] > 100).sum()) for f in frames]
    assert bars == sorted(bars) and bars[0] < bars[-1]
    stamps = [f.stamp_ns for f in frames]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert [f.seq for f in frames] == list(range(12))


def test_missing_or_undecodable_video_file(tmp_path: Path) -> None:
    with pytest.raises(CameraSourceError, match="video file not found"):
        VideoFileSource(tmp_path / "none.avi")
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"not a video" * 100)
    with pytest.raises(CameraSourceError, match="cannot open video file"):
        VideoFileSource(junk)


# ---- an image folder ------------------------------------------------------------------------------------
def test_image_folder_natural_order_skips_unreadable(tmp_path: Path) -> None:
    levels = {"img1.png": 10, "img2.png": 20, "img10.png": 100, "IMG3.jpg": 30}
    for name, v in levels.items():
        cv2.imwrite(str(tmp_path / name), np.full((30, 40, 3), v, np.uint8))
    (tmp_path / "img4.png").write_bytes(b"broken")
    (tmp_path / "notes.txt").write_text("not an image")
    (tmp_path / "sub").mkdir()
    ev = Events()
    with ImageFolderSource(tmp_path, fps=500, loop=False, output=OutputFormat(encoding="mono8"), on_event=ev) as src:
        frames, end = _drain(src)
    assert [f.name for f in frames] == ["img1.png", "img2.png", "IMG3.jpg", "img10.png"]
    assert [int(np.median(f.image)) for f in frames] == [10, 20, 30, 100]
    assert "showed all 4 images (1 unreadable skipped: img4.png)" in end
    s = src.snapshot()
    assert s.read_failures == 1 and "img4.png" in s.last_error and s.header_frames == 5


def test_open_and_close_show_in_connected_and_a_closed_source_ends(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "a.png"), np.full((30, 40, 3), 7, np.uint8))
    _write_video(tmp_path / "clip.avi", 3)
    for src in (ImageFolderSource(tmp_path, fps=500), VideoFileSource(tmp_path / "clip.avi", fps=500)):
        assert not src.snapshot().connected
        with src:
            assert src.snapshot().connected
            assert src.next_frame() is not None
        assert not src.snapshot().connected
        with pytest.raises(EndOfStream, match="closed"):
            src.next_frame()


def test_image_folder_loops_and_keeps_16_bit(tmp_path: Path) -> None:
    a = (np.arange(12 * 16, dtype=np.uint16).reshape(12, 16) * 300).astype(np.uint16)
    cv2.imwrite(str(tmp_path / "a.png"), a)
    cv2.imwrite(str(tmp_path / "b.png"), a[::-1].copy())
    with ImageFolderSource(tmp_path, fps=500, loop=True, output=OutputFormat(encoding="mono16")) as src:
        frames = [src.next_frame() for _ in range(5)]
    assert [f.name for f in frames] == ["a.png", "b.png", "a.png", "b.png", "a.png"]
    np.testing.assert_array_equal(frames[0].image, a)
    np.testing.assert_array_equal(frames[1].image, a[::-1])
    assert src.snapshot().loops == 2


def test_empty_or_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(CameraSourceError, match="no images in folder"):
        ImageFolderSource(tmp_path)
    with pytest.raises(CameraSourceError, match="image folder not found"):
        ImageFolderSource(tmp_path / "nope")
    with pytest.raises(CameraSourceError, match="fps"):
        ImageFolderSource(tmp_path, fps=0)


# ---- a stream that disappears and comes back ---------------------------------------------------------
def _wait(pred: Callable[[], bool], timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return pred()


def test_stream_drops_and_reconnects_with_backoff(mjpeg_server, take_frames) -> None:
    server = mjpeg_server(fps=100.0).start()
    ev = Events()
    src = StreamSource(server.url, fps=0, output=OutputFormat(encoding="mono8"), on_event=ev,
                       reconnect_initial_s=0.05, reconnect_max_s=0.2, timeout_s=2.0)
    try:
        src.open()
        before = take_frames(src, 5)
        assert len(before) == 5 and before[0].image.shape == (48, 64)
        assert src.snapshot().connected and src.snapshot().reconnects == 0

        server.stop()
        assert _wait(lambda: not src.snapshot().connected), "the source did not notice the stream ending"
        assert _wait(lambda: src.snapshot().reconnect_attempts >= 2)  # it keeps trying, with back-off
        t = time.monotonic()
        assert src.next_frame(0.3) is None  # no frame while down, and no hang
        assert time.monotonic() - t < 5.0

        server.start()  # same port
        after = take_frames(src, 5)
        s = src.snapshot()
        assert len(after) == 5 and s.connected
        assert s.reconnects == 1 and s.read_failures >= 1
        assert any("reconnected" in m for m in ev.at("info"))
        assert all(a.stamp_ns > before[-1].stamp_ns for a in after)
    finally:
        src.close()
        server.stop()


def test_stream_keeps_only_the_newest_frame_for_a_slow_consumer(mjpeg_server, take_frames) -> None:
    server = mjpeg_server(fps=200).start()
    src = StreamSource(server.url, timeout_s=2.0)
    try:
        src.open()
        assert take_frames(src, 1)
        got = []
        for _ in range(4):
            time.sleep(0.15)  # a consumer slower than the stream
            f = src.next_frame(1.0)
            assert f is not None
            got.append(f)
        s = src.snapshot()
        assert s.drops > 0 and s.captured > s.frames
        assert [f.seq for f in got] == sorted(f.seq for f in got)
    finally:
        src.close()
        server.stop()


def test_stream_not_up_at_start_is_retried_in_the_background(mjpeg_server, take_frames) -> None:
    server = mjpeg_server(fps=100.0)
    server.start()
    port = server.port
    server.stop()
    src = StreamSource(f"http://127.0.0.1:{port}/stream.mjpg", reconnect_initial_s=0.05, reconnect_max_s=0.1,
                       timeout_s=2.0, on_event=Events())
    try:
        src.open()  # does not raise: a drone's camera may come up later
        assert _wait(lambda: src.snapshot().reconnect_attempts >= 1)
        mjpeg_server(port=port, fps=100.0).start()
        assert len(take_frames(src, 3)) == 3
        assert src.snapshot().reconnects == 0  # the first connection is not a re-connection
    finally:
        src.close()


def test_backoff_doubles_to_its_cap_and_resets() -> None:
    b = Backoff(0.5, 3.0)
    assert [b.next_delay() for _ in range(5)] == [0.5, 1.0, 2.0, 3.0, 3.0]
    b.reset()
    assert b.next_delay() == 0.5
    with pytest.raises(CameraSourceError):
        Backoff(0.0, 1.0)


# ---- devices and source selection -------------------------------------------------------------------------
@pytest.mark.parametrize("device", [99, "99", "/dev/video99"])
def test_missing_device_is_one_clear_error(device: object) -> None:
    with pytest.raises(CameraSourceError) as info:
        DeviceSource(device)  # type: ignore[arg-type]
    msg = str(info.value)
    assert msg.startswith("camera device /dev/video99 does not exist (") and "\n" not in msg


def test_a_file_that_is_not_a_device(tmp_path: Path) -> None:
    with pytest.raises(CameraSourceError, match="not a camera device"):
        DeviceSource("/dev/../" + str(tmp_path).lstrip("/"))


@pytest.mark.parametrize(("source", "kind"), [
    ("0", "device"), ("/dev/video3", "device"), ("rtsp://192.168.1.1/live", "stream"),
    ("http://10.0.0.1:8080/video.mjpg", "stream"), ("https://cam/x", "stream"), ("udp://0.0.0.0:5600", "stream"),
])
def test_source_kind(source: str, kind: str) -> None:
    assert source_kind(source) == kind


def test_source_kind_of_paths(tmp_path: Path) -> None:
    (tmp_path / "v.avi").write_bytes(b"")
    assert source_kind(str(tmp_path)) == "folder"
    assert source_kind(str(tmp_path / "v.avi")) == "file"
    assert source_kind(f"file://{tmp_path / 'v.avi'}") == "file"
    with pytest.raises(CameraSourceError, match="camera source not found"):
        source_kind(str(tmp_path / "missing.avi"))
    with pytest.raises(CameraSourceError, match="unsupported URL scheme"):
        source_kind("ftp://host/video")
    with pytest.raises(CameraSourceError, match="no camera source"):
        source_kind(" ")


def test_output_format() -> None:
    assert OutputFormat(0, 0).target_size(640, 480) == (640, 480)
    assert OutputFormat(320, 0).target_size(640, 480) == (320, 240)
    assert OutputFormat(0, 120).target_size(640, 480) == (160, 120)
    out = OutputFormat(8, 6, "bgra8").apply(np.zeros((12, 16), np.uint8))
    assert out.shape == (6, 8, 4)
    with pytest.raises(CameraSourceError, match="unsupported output encoding"):
        OutputFormat(encoding="yuv422")
